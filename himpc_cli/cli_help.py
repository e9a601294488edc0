"""The ``--help`` of a stage command: typer's usage and options, then a worked example of
that stage and a table of every config key it takes (default, unit, meaning), read from
the dataclass schemas' field docstrings (``config/docs.py``) and the composed defaults.

The table is built only when ``--help`` is asked for (composing a config takes a fraction
of a second; the CLI's other paths never pay for it).
"""

from __future__ import annotations

import typer.core

EXAMPLES: dict[str, list[tuple[str, str]]] = {
    "collect": [
        ("himpc collect collection=smoke seed=1", "a small 200-sample dataset, seed 1"),
        (
            "himpc collect collection=cover robot=micro_iges_positive",
            "data covering the tracking paths, all-positive link-length errors",
        ),
    ],
    "import-data": [
        (
            "himpc import-data file=snake_log.csv robot_name=planar_snake "
            "'columns.motors=[m1,m2,m3]' 'columns.tip=[tip_x,tip_y,tip_z]'",
            "your robot's logged samples as a dataset (tip noise estimated from repeated "
            "postures, else learned by train-bnn)",
        ),
        (
            "himpc import-data file=log.csv 'columns.motors=[servo_.*]' "
            "'columns.tip=[x_mm,y_mm,z_mm]' units.motor=length units.length_to_m=0.001 "
            "'noise.tip_position_std_xyz=[3.5e-3,5.2e-3,3.5e-4]'",
            "every servo_* column a motor, mm to m, the tip noise given per axis [m]",
        ),
    ],
    "train-bnn": [
        ("himpc train-bnn dataset=latest bnn=smoke seed=2", "small networks on the newest dataset"),
        ("himpc train-bnn -m seed=0,1,2", "three seeds (a sweep)"),
    ],
    "evaluate-model": [
        ("himpc evaluate-model model=latest", "Table I of the newest model on its dataset"),
    ],
    "track": [
        (
            "himpc track path=triangle controller=himpc model=latest",
            "Hi-MPC along the shipped triangle (conf/path/triangle.yaml)",
        ),
        (
            "himpc track path=lemniscate controller=primary path.duration=30",
            "the primary MPC along a figure-eight in 30 s",
        ),
        (
            "himpc track path=polygon 'path.vertices=[[0.015,0],[0,0.012],[-0.01,-0.005]]'",
            "your own polygon (corners [x, y] in m at path.z)",
        ),
    ],
    "guide": [
        (
            "himpc guide path=star guide.rounds=2",
            "two data rounds for the star: excite where σ_P was high, retrain, track again",
        ),
        (
            "himpc guide backend=hardware path=star guide.dry_run=true guide.run=<run id>",
            "list the postures round 1 would excite on the robot (nothing moves)",
        ),
    ],
    "compare": [
        ("himpc compare", "the newest run per controller × path of the newest model"),
        ("himpc compare 'runs=[run-3240f1ad,run-34fac7b4]'", "these runs"),
    ],
    "reproduce": [
        ("himpc reproduce experiment=smoke", "the whole study on a small dataset (~1 min)"),
        ("himpc reproduce", "the paper reproduction"),
    ],
}
"""Worked examples per stage command: (command line, what it does)."""


def stage_help_class(name: str, config_name: str) -> type[typer.core.TyperCommand]:
    """A typer command class whose ``--help`` adds the examples and config keys of stage
    ``name`` (primary config ``conf/<config_name>.yaml``)."""

    class StageHelpCommand(typer.core.TyperCommand):
        def format_help(self, ctx, formatter):  # type: ignore[no-untyped-def]
            result = super().format_help(ctx, formatter)
            print_stage_reference(name, config_name)
            return result

    StageHelpCommand.__name__ = f"StageHelpCommand_{config_name}"
    return StageHelpCommand


def print_stage_reference(name: str, config_name: str) -> None:
    """Print the examples and the config key table of one stage (stdout)."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    from himpc_cli.config.docs import config_keys, first_sentence, plain
    from himpc_cli.errors import UserError
    from himpc_cli.hydra_bridge import compose_config

    console = Console()
    if not console.is_terminal:  # piped: wide enough that nothing is cut
        console = Console(width=200)
    examples = EXAMPLES.get(name, [])
    if examples:
        console.print("[bold]Examples[/]", highlight=False)
        for line, what in examples:
            console.print(Text(f"  {line}"), soft_wrap=True)
            console.print(Text(f"      {what}", style="dim"), soft_wrap=True)
        console.print()
    try:
        cfg = compose_config(config_name, [], with_hydra=False)
    except UserError as exc:
        console.print(f"(config keys unavailable: {exc})")
        return
    table = Table(
        title=f"Config keys of `himpc {name}` (conf/{config_name}.yaml; set with "
        "key=value, ??? = required)",
        title_justify="left",
        expand=False,
    )
    table.add_column("key", overflow="fold", style="bold")
    table.add_column("default", overflow="fold")
    table.add_column("unit", overflow="fold")
    table.add_column("meaning", overflow="fold")
    for key in config_keys(cfg):
        table.add_row(
            *(Text(v) for v in (key.key, key.default, key.unit, plain(first_sentence(key.doc))))
        )
    console.print(table)
