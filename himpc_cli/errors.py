"""Errors the user can fix, and the exit codes the CLI maps them to.

A ``UserError`` is bad input (an override, a config value, an artifact reference, a
corrupt file): the CLI prints its message on ONE line to stderr, prefixed ``error:``, and
exits with ``EXIT_USER_ERROR`` without a traceback. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

EXIT_USER_ERROR = 2
"""Exit code of bad input (same as a click/argparse usage error)."""
EXIT_INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT), the shell convention."""
EXIT_TERMINATED = 143
"""Exit code after SIGTERM (128 + 15), handled like Ctrl-C."""
EXIT_STORE_DAMAGED = 3
"""Exit code of ``himpc store verify`` when it found a damaged artifact, a broken lineage
link or a leftover temp folder."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's ``KeyboardInterrupt`` so the same clean-up runs
    (temp folders removed, nothing half-written); the CLI exits ``EXIT_TERMINATED``."""


class UserError(Exception):
    """Bad input the user can fix; ``str(err)`` is a message naming the offending field,
    file or id."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


def one_line(message: object) -> str:
    """``message`` squeezed onto one line: whitespace runs (newlines, tabs) become one
    space."""
    return " ".join(str(message).split())
