"""What a multirun needs beyond one machine (SLURM through ``hydra/launcher=submitit_slurm``).

- The job reports the bridge collects (one small JSON per job) must be written where the
  compute nodes and the submitting process both see them: a hidden folder under the
  store root (``paths.root``, which a cluster must share anyway), not the submitting
  host's ``/tmp``.
- submitit polls ``sacct`` for job states. On a cluster without accounting (a one-node
  test cluster, ``AccountingStorageType=accounting_storage/none``) every poll fails and
  submitit logs a warning each time; the jobs still finish (submitit sees their result
  files). :func:`quiet_sacct` shows that warning once, with what it means, and drops the
  repeats.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

SACCT_MARKER = "Bypassing sacct error"
"""Start of the message submitit logs when ``sacct`` fails (submitit.core.core)."""
REPORT_PREFIX = ".himpc-jobs-"
"""Prefix of the temporary job-report folder under the store root."""


def report_dir(shared_root: str | Path | None) -> Path:
    """A new empty folder for job reports: under ``shared_root`` (created if needed) when
    given, else in the system temp dir."""
    if shared_root is None:
        return Path(tempfile.mkdtemp(prefix=REPORT_PREFIX))
    root = Path(shared_root)
    root.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=REPORT_PREFIX, dir=root))


class _SacctOnce(logging.Filter):
    """Replaces submitit's repeated sacct warning by one explanatory note."""

    def __init__(self) -> None:
        super().__init__()
        self.seen = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if SACCT_MARKER not in record.getMessage():
            return True
        self.seen += 1
        if self.seen == 1:
            print(
                "note: sacct failed (SLURM accounting off?): job states come from "
                "submitit's result files only, so a job SLURM kills (time limit, node "
                "failure) is not noticed; enable accounting (slurmdbd) on a real cluster. "
                "Further sacct errors are not shown.",
                file=sys.stderr,
                flush=True,
            )
        return False


@contextlib.contextmanager
def quiet_sacct() -> Iterator[_SacctOnce]:
    """While active, submitit's sacct warnings are reduced to one note on stderr."""
    logger = logging.getLogger("submitit")
    flt = _SacctOnce()
    logger.addFilter(flt)
    try:
        yield flt
    finally:
        logger.removeFilter(flt)
