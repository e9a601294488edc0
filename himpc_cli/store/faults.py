"""Storage faults as user errors: can a folder be written, and what an ``OSError`` means.

A read-only store, a root that is a file, a full disk or a folder without write
permission are things the user fixes, not bugs: ``storage_error`` turns the ``OSError``
into a one-line ``UserError`` naming the path and the cause, and ``write_problem`` finds
the same faults up front by really writing a small probe file (``os.access`` cannot see
a full disk). A folder without any write permission bit (``chmod a-w``) counts as
read-only for root too, although the kernel would let root write there: a store made
read-only by permissions stays so for every user.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path

from himpc_cli.errors import UserError

PROBE_BYTES = 4096
"""Size of the probe file [bytes]: one block, so a full file system refuses it."""
MIN_FREE_BYTES = 1 << 20
"""Below this much free space [bytes] a store counts as full before anything is written."""
STORAGE_ERRNOS = frozenset(
    {
        errno.EROFS,
        errno.EACCES,
        errno.EPERM,
        errno.ENOSPC,
        errno.EDQUOT,
        errno.ENOTDIR,
        errno.EEXIST,
        errno.EISDIR,
        errno.ENAMETOOLONG,
        errno.EIO,
        errno.EFBIG,
    }
)
"""``OSError`` numbers that mean a storage fault (``is_storage_error``)."""
CAUSES = {
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EEXIST: "a file is in the way",
    errno.EIO: "input/output error",
    errno.EFBIG: "file too large for the file system",
}
"""Short causes printed after the path (else ``os.strerror``)."""


def is_storage_error(exc: BaseException) -> bool:
    """Whether ``exc`` is an ``OSError`` of the file system (see ``STORAGE_ERRNOS``)."""
    return isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS


def cause(exc: OSError) -> str:
    """The cause of ``exc`` in a few words."""
    if exc.errno in CAUSES:
        return CAUSES[exc.errno]
    return os.strerror(exc.errno) if exc.errno else str(exc)


def storage_error(
    exc: OSError, what: str = "", path: os.PathLike[str] | str | None = None
) -> UserError:
    """A one-line ``UserError``: ``[what: ]<path>: <cause>``; the path is the one the
    ``OSError`` names, else ``path``."""
    where = exc.filename if exc.filename is not None else path
    text = f"{where}: {cause(exc)}" if where is not None else cause(exc)
    return UserError(f"{what}: {text}" if what else text)


def nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def write_problem(folder: os.PathLike[str] | str) -> str | None:
    """Why nothing can be written under ``folder`` (``"<path>: <cause>"``), or None.

    Nothing is created: a folder that does not exist yet is checked at its nearest
    existing ancestor. The check writes (fsynced) and removes a ``PROBE_BYTES`` file and
    requires ``MIN_FREE_BYTES`` of free space.
    """
    folder = Path(folder).absolute()
    base = nearest_existing(folder)
    if not base.is_dir():
        return f"{base}: is a file, not a folder"
    try:
        mode = base.stat().st_mode
    except OSError as exc:
        return f"{base}: {cause(exc)}"
    if not mode & 0o222:
        return f"{base}: permission denied (no write permission, mode {mode & 0o777:o})"
    try:
        fd, probe = tempfile.mkstemp(prefix=".himpc-probe-", dir=base)
    except OSError as exc:
        return f"{base}: {cause(exc)}"
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(b"\0" * PROBE_BYTES)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        return f"{base}: {cause(exc)}"
    finally:
        try:
            os.unlink(probe)
        except OSError:
            pass
    try:
        free = shutil.disk_usage(base).free
    except OSError:
        return None
    if free < MIN_FREE_BYTES:
        return f"{base}: no space left on device ({free} bytes free)"
    return None
