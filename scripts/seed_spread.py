"""Seed-to-seed spread of a model trained with several seeds.

Train and evaluate one model per seed on the same data, then summarise::

    himpc train-bnn -m seed=0,1,2 dataset=<id> ...           # prints 3 model ids
    himpc evaluate-model -m model=<id0>,<id1>,<id2> dataset=<eval id> ...
    python scripts/seed_spread.py --root data <ev0> <ev1> <ev2>   # or --last 3

prints per axis the RMSE of each model, their mean, std and range, the ±2σ coverage and
the GP baseline's RMSE (``himpc_cli/evaluation/spread.py``); ``--json`` for the numbers.
"""

from __future__ import annotations

import argparse
import json
import sys

from rich.console import Console

from himpc_cli.errors import UserError
from himpc_cli.evaluation.spread import seed_spread
from himpc_cli.store import ArtifactStore


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", nargs="*", help="evaluation ids or unique prefixes")
    parser.add_argument("--root", default="data", help="artifact store (paths.root)")
    parser.add_argument("--last", type=int, default=0, help="use the N newest evaluations")
    parser.add_argument("--group", default="kinematic")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args()
    store = ArtifactStore(args.root)
    refs = list(args.evaluations)
    if args.last:
        refs += [m["id"] for m in store.list("evaluations") if "error" not in m][-args.last :]
    try:
        table, summary = seed_spread(store, refs, args.group)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        Console(width=max(Console().width, 120)).print(table.to_rich())
    return 0


if __name__ == "__main__":
    sys.exit(main())
