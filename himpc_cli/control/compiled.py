"""Compiled CasADi Functions: C code generation, the system C compiler, a checked cache.

``FunctionCompiler.compile(fn)`` returns ``fn`` as compiled code: the C source of ``fn``
(``casadi.CodeGenerator``, every constant of the model inlined) is built into a shared
library by the system C compiler and loaded with ``casadi.external``. The library is
cached in ``directory`` (for a controller: ``<store root>/.compiled/<model id>/``, beside
the model, outside the immutable artifacts) under ``<name>-<key>.so``, the key a SHA-256
of the generated source (so of the model's weights and the controller's structure), the
compiler's version, the flags and the CasADi version. Each library is written atomically
(a temporary file, then ``os.replace``) with a ``.sha256`` file of its content beside it;
a cached library is loaded only if its content matches that hash and it loads, otherwise
it is rebuilt (a note says why), never loaded silently.

The compiled Function has the same inputs, outputs and sparsities as ``fn`` and computes
the same operations in the same order; its results equal the interpreted ones to
round-off (compiler contractions, e.g. fused multiply-adds, may change the last bits).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from himpc_cli.control.config import COMPILED_MODES

CACHE_FOLDER = ".compiled"
"""Folder of the compiled libraries under a store's root (hidden: not an artifact kind)."""


class CompileError(RuntimeError):
    """The C compiler is missing or a build failed (one line)."""


@functools.cache
def compiler_identity(compiler: str) -> str:
    """The first line of ``<compiler> --version`` (enters the cache key); CompileError if
    the compiler cannot be run."""
    path = shutil.which(compiler)
    if path is None:
        raise CompileError(f"no C compiler {compiler!r} on PATH")
    try:
        out = subprocess.run(
            [path, "--version"], capture_output=True, text=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompileError(f"C compiler {compiler!r} does not run: {exc}") from None
    return f"{path}: {out.splitlines()[0] if out else '?'}"


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of a file's content."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)


@dataclass
class BuildRecord:
    """One Function made available compiled."""

    name: str
    """The Function's name."""
    seconds: float
    """Wall time of the C compiler [s] (0 when the cached library was loaded)."""
    cached: bool
    """Whether the cached library was loaded (no compiler run)."""


@dataclass
class FunctionCompiler:
    """Compiles CasADi Functions into ``directory`` (see module docstring)."""

    directory: Path
    """Cache folder of the libraries (created on the first build)."""
    compiler: str = "gcc"
    """The C compiler's command (looked up on PATH)."""
    flags: Sequence[str] = ("-O2",)
    """Optimisation flags (``-fPIC -shared`` are always added); they enter the key. A
    machine-specific flag such as ``-march=native`` makes the cached libraries unsafe
    on another CPU sharing the store."""
    records: list[BuildRecord] = field(default_factory=list)
    """Every Function compiled or loaded, in order."""
    note: Callable[[str], None] = _note
    """Where the one-line notes go (a rebuilt corrupt library)."""
    fallback: bool = False
    """A failed build returns the Function interpreted, with a note (``compiled=auto``),
    instead of raising CompileError (``on``)."""

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.flags = tuple(str(f) for f in self.flags)
        self.identity = compiler_identity(self.compiler)  # CompileError without one

    @property
    def build_seconds(self) -> float:
        """Total compiler time of this compiler's builds [s]."""
        return float(sum(r.seconds for r in self.records))

    def key(self, source: str) -> str:
        """The cache key of a generated source (24 hex digits)."""
        text = "\n".join([self.identity, " ".join(self.flags), ca.__version__, source])
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def compile(self, fn: ca.Function) -> ca.Function:
        """``fn`` as compiled code, from the cache when a checked library is there."""
        name = fn.name()
        with tempfile.TemporaryDirectory(prefix="himpc-cg-") as tmp:
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cg.add(fn)
            source_path = Path(cg.generate(tmp + os.sep))
            source = source_path.read_text()
            library = self.directory / f"{name}-{self.key(source)}.so"
            loaded = self._load_cached(name, library)
            if loaded is not None:
                self.records.append(BuildRecord(name, 0.0, True))
                return loaded
            try:
                seconds = self._build(source_path, library)
            except CompileError as exc:
                if not self.fallback:
                    raise
                self.note(f"{exc}: {name} runs interpreted (controller.compiled=auto)")
                return fn
        self.records.append(BuildRecord(name, seconds, False))
        return ca.external(name, str(library))

    def _load_cached(self, name: str, library: Path) -> ca.Function | None:
        """The cached library loaded, or None if there is none or it fails its check."""
        digest_file = library.with_suffix(".sha256")
        if not library.exists():
            return None
        try:
            expected = digest_file.read_text().strip()
        except OSError:
            expected = ""
        if sha256_of(library) != expected:
            self.note(f"compiled {library.name}: content does not match its hash; rebuilt")
            return None
        try:
            return ca.external(name, str(library))
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else "?"
            self.note(f"compiled {library.name} does not load ({first}); rebuilt")
            return None

    def _build(self, source: Path, library: Path) -> float:
        """Build ``source`` into ``library`` atomically; the compiler's wall time [s]."""
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{library.stem}-", suffix=".so.tmp", dir=self.directory
        )
        os.close(fd)
        tmp = Path(tmp_name)
        command = [
            self.compiler,
            *self.flags,
            "-fPIC",
            "-shared",
            str(source),
            "-o",
            str(tmp),
            "-lm",
        ]
        start = time.perf_counter()
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=3600)
            if done.returncode != 0:
                lines = (done.stderr or done.stdout or "?").strip().splitlines()
                raise CompileError(
                    f"{self.compiler} failed on {source.name} (exit {done.returncode}): "
                    f"{lines[0] if lines else '?'}"
                )
            seconds = time.perf_counter() - start
            digest = sha256_of(tmp)
            tmp_digest = tmp.with_suffix(".sha256.tmp")
            tmp_digest.write_text(digest + "\n")
            os.replace(tmp, library)
            os.replace(tmp_digest, library.with_suffix(".sha256"))
        finally:
            for leftover in (tmp, tmp.with_suffix(".sha256.tmp")):
                with contextlib.suppress(FileNotFoundError):
                    leftover.unlink()
        return seconds


def make_compiler(
    mode: str,
    directory: Path | None,
    flags: Sequence[str] = ("-O2",),
    compiler: str | None = None,
) -> FunctionCompiler | None:
    """The compiler of a ``compiled`` setting (``COMPILED_MODES``), or None for the
    interpreted path: ``off``; ``auto`` without a C compiler or a cache directory (a
    one-line note). ``compiler`` None: ``$CC`` or ``gcc``. ValueError for a bad mode,
    CompileError for ``on`` without a compiler."""
    if mode not in COMPILED_MODES:
        raise ValueError(f"compiled must be one of {', '.join(COMPILED_MODES)}, got {mode!r}")
    if mode == "off":
        return None
    cc = compiler or os.environ.get("CC") or "gcc"
    if directory is None:
        if mode == "on":
            raise CompileError("compiled=on needs a cache directory (a store)")
        return None
    try:
        return FunctionCompiler(Path(directory), cc, tuple(flags), fallback=mode == "auto")
    except CompileError as exc:
        if mode == "on":
            raise
        _note(f"{exc}: the controller runs interpreted (controller.compiled=auto)")
        return None
