"""`flyhil results`: write RESULTS.md (and the README's results block) from the committed rows under results/.

    flyhil results            # rewrite RESULTS.md, and README.md's block between its results markers
    flyhil results --check    # write nothing; exit 1 naming the stale file

Each row is results/<row-id>/ with the results.csv that `flyhil evaluate` wrote and a row.json saying what flew
(model and provenance, preset, trim, position source, scenario file, seed, command, commit). See harness/results.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("results", help="generate RESULTS.md from the committed result rows", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if a generated file is stale")
    p.add_argument("--root", type=Path, help="the checkout holding results/ (default: this package's)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harness.results import ROOT, stale, write

    root = args.root or ROOT
    if args.check:
        old = stale(root)
        if old:
            names = ", ".join(str(p.relative_to(root)) for p in old)
            print(f"flyhil results: {names} stale: run `flyhil results` and commit it", file=sys.stderr)
            return 1
        print("flyhil results: up to date")
        return 0
    written = write(root)
    print(f"flyhil results: wrote {', '.join(str(p.relative_to(root)) for p in written)}" if written
          else "flyhil results: nothing to write")  # fmt: skip
    return 0
