"""A sample table as an MCAP recording (JSON messages, JSON schemas), and back, exactly.

The recording is the Foxglove-facing, self-describing record of a dataset. Each row of the
frame becomes up to three messages at ``log_time`` = the row's ``t`` in integer ns
(``t`` in s; the row number if the frame has no usable ``t`` column):

* ``/motors``: every indexed column group ``<base>_0 .. <base>_{n-1}`` as an array field
  ``<base>`` (e.g. ``theta_cmd``, ``theta``, ``theta_dot``, ``tau``, ``tau_true``);
* ``/tip``: every point group ``<base>_x/y/z`` as ``{"x", "y", "z"}`` (``p``, ``p_true``,
  ``p_app``);
* ``/sample``: every other column as a scalar field (``t``, ``trajectory``, ``split``).

Every message carries ``index`` (the row number) so the rows are rebuilt independently of
message order. The layout is derived from the column names, so any table of numeric,
boolean or string columns works (e.g. an imported file without ``p_app`` or ``tau``).
The column order and dtypes are stored in the MCAP metadata record ``himpc.frame``;
reading back gives exactly the original columns, dtypes and values (floats are written
with ``repr``, which round-trips float64 exactly). The index is not stored: reading gives
a ``RangeIndex``. NaN/inf are written as JSON ``NaN``/``Infinity`` tokens (Python reads
them back exactly; strict JSON parsers such as Foxglove's may reject those messages).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
from mcap.reader import make_reader
from mcap.writer import Writer

FRAME_METADATA = "himpc.frame"
"""Name of the MCAP metadata record holding the column order and dtypes."""
LAYOUT_VERSION = "1"
MOTORS, TIP, SAMPLE = "/motors", "/tip", "/sample"
TIME_COLUMN = "t"
AXES = ("x", "y", "z")
_INDEXED = re.compile(r"^(?P<base>.+)_(?P<i>\d+)$")
_POINT = re.compile(r"^(?P<base>.+)_(?P<axis>[xyz])$")

UNITS: dict[str, str] = {
    "t": "time [s]",
    "trajectory": "trajectory number [-]",
    "split": "train or test",
    "theta_cmd": "commanded motor positions [rad]",
    "theta": "measured motor positions [rad]",
    "theta_dot": "measured motor velocities [rad/s]",
    "tau": "measured (noisy) motor torques [N·m]",
    "tau_true": "noiseless motor torques [N·m]",
    "p": "measured (noisy) tip position [m]",
    "p_true": "true tip position [m]",
    "p_app": "approximate-model tip position P_app(θ) [m]",
}
"""Descriptions written into the JSON schemas for the known fields."""


@dataclass
class Layout:
    """Which columns go to which channel field (derived by ``layout_for``)."""

    vectors: dict[str, list[str]] = field(default_factory=dict)
    """``/motors`` field -> its columns, in element order."""
    points: dict[str, list[str]] = field(default_factory=dict)
    """``/tip`` field -> its x, y, z columns."""
    scalars: list[str] = field(default_factory=list)
    """``/sample`` fields (one column each)."""


def layout_for(columns: Iterable[str]) -> Layout:
    """Group column names into channel fields (see module docstring)."""
    columns = [str(c) for c in columns]
    if "index" in columns:
        raise ValueError("a column may not be called 'index' (reserved for the row number)")
    taken: set[str] = set()
    layout = Layout()
    groups: dict[str, dict[int, str]] = {}
    for col in columns:
        m = _INDEXED.match(col)
        if m:
            groups.setdefault(m["base"], {})[int(m["i"])] = col
    for base, members in groups.items():
        if sorted(members) != list(range(len(members))):
            continue
        layout.vectors[base] = [members[i] for i in range(len(members))]
        taken.update(members.values())
    points: dict[str, dict[str, str]] = {}
    for col in columns:
        m = _POINT.match(col)
        if m and col not in taken:
            points.setdefault(m["base"], {})[m["axis"]] = col
    for base, members in points.items():
        if set(members) == set(AXES) and base not in layout.vectors:
            layout.points[base] = [members[a] for a in AXES]
            taken.update(members.values())
    layout.scalars = [c for c in columns if c not in taken]
    if set(layout.scalars) & (set(layout.vectors) | set(layout.points)):
        # a scalar column named like a group field (e.g. 'p' beside 'p_x'): no grouping
        return Layout(scalars=columns)
    return layout


def _json_type(dtype: np.dtype | Any) -> str:
    kind = getattr(dtype, "kind", "O")
    return {"f": "number", "i": "integer", "u": "integer", "b": "boolean"}.get(kind, "string")


def _check_dtype(name: str, dtype: Any) -> None:
    if getattr(dtype, "kind", None) in ("f", "i", "u", "b"):
        return
    if str(dtype) in ("object", "str", "string"):
        return
    raise ValueError(f"column '{name}': dtype {dtype} is not supported (numeric, bool, str)")


def _schema(title: str, props: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


def _describe(name: str, schema: dict[str, Any]) -> dict[str, Any]:
    if name in UNITS:
        schema["description"] = UNITS[name]
    return schema


def restore_column(values: Any, dtype: str) -> Any:
    """``values`` as an array/Series of the dtype named ``dtype`` (as ``str(dtype)``)."""
    try:
        np_dtype = np.dtype(dtype)
    except TypeError:
        np_dtype = None
    if np_dtype is not None and np_dtype.kind in ("f", "i", "u", "b"):
        return np.asarray(values, dtype=np_dtype)
    if np_dtype is not None and np_dtype.kind == "O":
        out = np.empty(len(values), dtype=object)
        out[:] = list(values)
        return out
    return pd.array(list(values), dtype=dtype)


def _log_times(frame: pd.DataFrame) -> list[int]:
    n = len(frame)
    if TIME_COLUMN in frame.columns and frame[TIME_COLUMN].dtype.kind == "f":
        t = frame[TIME_COLUMN].to_numpy(dtype=float)
        if n and np.all(np.isfinite(t)) and np.all(t >= 0.0):
            return [int(round(v * 1e9)) for v in t.tolist()]
    return list(range(n))


def write_frame_mcap(
    frame: pd.DataFrame, path: str | Path | BinaryIO, metadata: dict[str, str] | None = None
) -> None:
    """Write ``frame`` to ``path`` (a file path or a binary stream) as an MCAP recording
    (see module docstring).

    ``metadata``: extra string pairs stored in the MCAP metadata record ``himpc.info``.
    """
    columns = [str(c) for c in frame.columns]
    if len(set(columns)) != len(columns):
        raise ValueError("duplicate column names")
    for name in columns:
        _check_dtype(name, frame[name].dtype)
    layout = layout_for(columns)
    dtypes = {c: frame[c].dtype for c in columns}
    values = {c: frame[c].tolist() for c in columns}
    n = len(frame)
    log_times = _log_times(frame)
    with contextlib.ExitStack() as stack:
        stream = path if hasattr(path, "write") else stack.enter_context(open(path, "wb"))
        writer = Writer(stream)
        writer.start(profile="", library="himpc-cli")
        channels: list[tuple[int, Any]] = []
        index_prop = {"index": {"type": "integer", "description": "row number [-]"}}
        if layout.vectors:
            props = dict(index_prop)
            for base, cols in layout.vectors.items():
                props[base] = _describe(
                    base,
                    {
                        "type": "array",
                        "minItems": len(cols),
                        "maxItems": len(cols),
                        "items": {"type": _json_type(dtypes[cols[0]])},
                    },
                )
            sid = writer.register_schema("himpc.Motors", "jsonschema", _schema("Motors", props))
            cid = writer.register_channel(MOTORS, "json", sid)
            cols_by_base = [
                (base, [values[c] for c in cols]) for base, cols in layout.vectors.items()
            ]
            channels.append(
                (
                    cid,
                    lambda i, cb=cols_by_base: {
                        "index": i,
                        **{b: [v[i] for v in vs] for b, vs in cb},
                    },
                )
            )
        if layout.points:
            props = dict(index_prop)
            for base, cols in layout.points.items():
                props[base] = _describe(
                    base,
                    {
                        "type": "object",
                        "properties": {
                            a: {"type": _json_type(dtypes[c])}
                            for a, c in zip(AXES, cols, strict=True)
                        },
                    },
                )
            sid = writer.register_schema("himpc.Tip", "jsonschema", _schema("Tip", props))
            cid = writer.register_channel(TIP, "json", sid)
            pts = [(base, [values[c] for c in cols]) for base, cols in layout.points.items()]
            channels.append(
                (
                    cid,
                    lambda i, pt=pts: {
                        "index": i,
                        **{b: {"x": x[i], "y": y[i], "z": z[i]} for b, (x, y, z) in pt},
                    },
                )
            )
        props = dict(index_prop)
        for name in layout.scalars:
            props[name] = _describe(name, {"type": _json_type(dtypes[name])})
        sid = writer.register_schema("himpc.Sample", "jsonschema", _schema("Sample", props))
        cid = writer.register_channel(SAMPLE, "json", sid)
        scal = [(name, values[name]) for name in layout.scalars]
        channels.append((cid, lambda i, sc=scal: {"index": i, **{k: v[i] for k, v in sc}}))
        encode = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode
        for i in range(n):
            for seq, (channel_id, message) in enumerate(channels):
                writer.add_message(
                    channel_id,
                    log_time=log_times[i],
                    publish_time=log_times[i],
                    data=encode(message(i)).encode(),
                    sequence=i * 3 + seq,
                )
        writer.add_metadata(
            FRAME_METADATA,
            {
                "layout_version": LAYOUT_VERSION,
                "n_rows": str(n),
                "columns": json.dumps(columns),
                "dtypes": json.dumps([str(dtypes[c]) for c in columns]),
            },
        )
        if metadata:
            writer.add_metadata("himpc.info", {str(k): str(v) for k, v in metadata.items()})
        writer.finish()


def read_frame_mcap(path: str | Path | bytes) -> pd.DataFrame:
    """Rebuild the frame written by ``write_frame_mcap`` (exact columns, dtypes, values)
    from a file or from its bytes (as ``ArtifactStore.read_file`` gives them).

    Raises ``ValueError`` if the file is not such a recording.
    """
    if isinstance(path, bytes):
        source, path = io.BytesIO(path), "<bytes>"
    else:
        source = open(path, "rb")  # noqa: SIM115 - closed by the with below
    with source as stream:
        reader = make_reader(stream)
        meta = next((m.metadata for m in reader.iter_metadata() if m.name == FRAME_METADATA), None)
        if meta is None:
            raise ValueError(f"{path}: no '{FRAME_METADATA}' metadata record")
        columns: list[str] = json.loads(meta["columns"])
        dtypes: list[str] = json.loads(meta["dtypes"])
        n = int(meta["n_rows"])
        raw: dict[str, list[bytes]] = {MOTORS: [], TIP: [], SAMPLE: []}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic in raw:
                raw[channel.topic].append(message.data)
    layout = layout_for(columns)
    out: dict[str, list[Any]] = {c: [None] * n for c in columns}
    for topic, chunks in raw.items():
        if not chunks:
            continue
        messages = json.loads(b"[" + b",".join(chunks) + b"]")  # one bulk decode
        if len(messages) != n:
            raise ValueError(f"{path}: {topic} has {len(messages)} messages, expected {n}")
        for msg in messages:
            i = msg["index"]
            if topic == MOTORS:
                for base, cols in layout.vectors.items():
                    for c, v in zip(cols, msg[base], strict=True):
                        out[c][i] = v
            elif topic == TIP:
                for base, cols in layout.points.items():
                    p = msg[base]
                    for c, a in zip(cols, AXES, strict=True):
                        out[c][i] = p[a]
            else:
                for c in layout.scalars:
                    out[c][i] = msg[c]
    for c, dtype in zip(columns, dtypes, strict=True):
        if _is_numpy(dtype) and np.dtype(dtype).kind == "f":
            out[c] = [math.nan if v is None else v for v in out[c]]
    restored = {c: restore_column(out[c], d) for c, d in zip(columns, dtypes, strict=True)}
    return pd.DataFrame(restored, columns=columns)


def _is_numpy(dtype: str) -> bool:
    try:
        np.dtype(dtype)
    except TypeError:
        return False
    return True
