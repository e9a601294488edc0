"""``himpc emulate`` in its own process and ``himpc collect backend=hardware`` in this one,
over python-can's ``udp_multicast`` interface (loopback multicast: no kernel module, no
root), on a UDP port of their own."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import himpc, last_line
from test_hardware import read_log

from himpc_cli.store import ArtifactStore

GROUP = "239.74.163.2"


@pytest.mark.slow
def test_collect_against_an_emulator_in_another_process(tmp_path: Path):
    port = 20000 + os.getpid() % 20000
    bus = [
        "backend.bus.interface=udp_multicast",
        f"backend.bus.channel={GROUP}",
        f"+backend.bus.options.port={port}",
    ]
    root = tmp_path / "store"
    emulator = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "himpc_cli.cli",
            "emulate",
            *bus,
            "duration=300",
            f"paths.root={root}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    try:
        ready, _, _ = select.select([emulator.stdout], [], [], 60.0)
        line = emulator.stdout.readline() if ready else ""
        assert line.startswith("emulating 5 CiA 402 drives"), (line, emulator.poll())
        assert f"udp_multicast/{GROUP}" in line
        result = himpc(
            "collect",
            "backend=hardware",
            *bus,
            "backend.realtime=false",
            "collection=smoke",
            f"paths.root={root}",
        )
        assert result.exit_code == 0, result.stdout + result.stderr
    finally:
        emulator.send_signal(signal.SIGTERM)  # (SIGINT: ignored in a background job's child)
        out, err = emulator.communicate(timeout=30)
    assert emulator.returncode == 143, out + err  # stopped by SIGTERM, cleanly
    frame, manifest = ArtifactStore(root).load_dataset(last_line(result))
    assert manifest["backend"] == "hardware" and len(frame) == 300
    assert np.all(np.isfinite(frame[[f"p_{a}" for a in "xyz"]].to_numpy()))
    logs = sorted((root / "logs").glob("collect-*/hw-*.mcap"))
    messages, meta = read_log(logs[-1])
    assert meta["outcome"] == "ok"
    bring_up = [e for e in messages["/hw/events"] if e["kind"] == "bring_up"]
    assert f"on udp_multicast/{GROUP}" in bring_up[0]["message"]
    assert sum(c["phase"] == "run" for c in messages["/hw/cycle"]) >= 300
