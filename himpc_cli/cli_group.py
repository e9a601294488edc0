"""The command groups of ``himpc`` (the root and ``store``): one line for an unknown
command and for an interrupt inside a command.

* ``himpc frobnicate`` prints ``error: no such command 'frobnicate' (commands: ...)`` and
  exits 2 (typer prints a five-line box).
* SIGINT / SIGTERM while a command runs prints ``interrupts.line`` and exits 130 / 143
  (typer would exit 130 without a word after either signal).
"""

from __future__ import annotations

import sys
from typing import Any

import typer
import typer.core

from himpc_cli import interrupts
from himpc_cli.errors import EXIT_USER_ERROR


class HimpcGroup(typer.core.TyperGroup):
    """A typer group with the one-line unknown-command error and interrupt line."""

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        """The command ``args[0]`` names; an unknown name is a one-line error (exit 2)."""
        name = args[0] if args else ""
        if (
            name
            and not name.startswith("-")
            and not ctx.resilient_parsing
            and self.get_command(ctx, name) is None
        ):
            commands = [
                n
                for n in self.list_commands(ctx)
                if not getattr(self.get_command(ctx, n), "hidden", False)
            ]
            named = " ".join([*ctx.command_path.split()[1:], name])  # 'store frob'
            print(
                f"error: no such command '{named}' (commands: {', '.join(commands)})",
                file=sys.stderr,
            )
            raise typer.Exit(EXIT_USER_ERROR)
        return super().resolve_command(ctx, args)

    def invoke(self, ctx: Any) -> Any:
        """Run the command; an interrupt prints its one line and exits 130 / 143."""
        if ctx.parent is None:  # the root group: a new command starts (a stage command
            interrupts.begin(starting=False)  # is in start-up again until its body runs)
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:
            raise typer.Exit(interrupts.report(exc)) from None
