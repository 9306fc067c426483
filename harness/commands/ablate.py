"""`flyhil ablate ABLATION.toml`: which departures from the paper matter. Every variant of an ablation file
(its base presets plus or minus each row of docs/learner.md's departures table, and its own [[variants]]) is
trained once per training seed and flown by its policy alone, as Ray tasks on this machine or a cluster, then
tabled as mean ± sd across the seeds (docs/ablation.md).

Each (variant, seed) runs in OUT/cells/<variant>/seed<N>/ through the stages of `flyhil reproduce`; a rerun
skips the cells that are done and resumes the rest. OUT/table.md and OUT/table.csv hold the table, with the
protocol and the compute, rewritten after each finished cell and when a run ends, interrupted or not
(`--table-only`: at once, running nothing). `--export DIR` copies what a commit of OUT keeps, of the finished
cells, into DIR each time (a folder in the checkout, such as docs/experiments/ablation/<name>, to commit from
while the run goes on). Needs Ray: pip install -e '.[ray]'.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from harness.commands.sweep import add_ray_options, check_ray


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ablate", help="variants of the presets x training seeds, flown and tabled, on Ray",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("ablation", type=Path, help="the ablation file (ablations/*.toml)")
    add_ray_options(p, "ablation", "runs/ablations/<file's name>; a committed one resumes where it stopped")
    p.add_argument("--table-only", action="store_true",
                   help="run nothing: write the table of the cells finished so far")  # fmt: skip
    p.add_argument("--export", type=Path, metavar="DIR",
                   help="after each finished cell, copy the table and the finished cells' records to DIR")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.table_only:
        check_ray(args, "ablate")
    from harness.ablate import run as run_ablation

    out = (args.out or Path("runs") / "ablations" / args.ablation.stem).resolve()
    table = run_ablation(args.ablation, out, args.address, args.cpus, table_only=args.table_only,
                         export_to=args.export and args.export.resolve())  # fmt: skip
    print(f"table              {table}")
    print(f"csv                {out / 'table.csv'}")
    return 0
