"""The ``himpc`` entry point: signals handled from its first instruction, then the
command line of ``commands.py``.

``main`` installs the SIGINT / SIGTERM handlers (``interrupts``) before anything heavy is
imported (the command modules import Hydra and torch), so an interrupt at any time prints
one line and exits 130 / 143 without a traceback. The names of ``commands`` (``app``,
``default_root``, ...) are looked up there on first use: ``from himpc_cli.cli import
app`` works and importing this module stays light.
"""

from __future__ import annotations

from typing import Any

from himpc_cli import interrupts


def main() -> None:
    """Console-script entry point."""
    try:
        interrupts.install()
        from himpc_cli.commands import app

        app()
    except KeyboardInterrupt as exc:  # in the imports (inside a command: cli_group)
        raise SystemExit(interrupts.report(exc)) from None
    finally:
        interrupts.at_exit()


def __getattr__(name: str) -> Any:
    if name.startswith("__"):  # the import system's probes (__path__, ...): not commands'
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import himpc_cli.commands as commands

    try:
        return getattr(commands, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


if __name__ == "__main__":  # pragma: no cover
    main()
