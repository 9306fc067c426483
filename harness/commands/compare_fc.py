"""`flyhil compare-fc`: the emulated Betaflight 3.5.7 and its SITL fly the same scripted RC, trace for trace."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    # `flyhil compare-fc`; the module's name answers too (every COMMANDS entry is a command: tests/test_cli.py).
    p = sub.add_parser("compare_fc", aliases=["compare-fc"], description=__doc__,
                       help="compare the emulated FC with Betaflight's SITL, trace for trace")  # fmt: skip
    p.add_argument("--sitl", metavar="PATH", help="the Betaflight 3.5.7 SITL binary (default: $FLYHIL_SITL)")
    p.add_argument("--out", default="docs/experiments", metavar="DIR",
                   help="writes DIR/sitl-compare.md and DIR/sitl/*.png")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import shlex
    import sys
    from pathlib import Path

    from harness.fc_sitl.backend import sitl_path
    from harness.fc_sitl.compare import fly_session, write_report

    binary = sitl_path(args.sitl)
    emu = fly_session("emulated", seed=args.seed)
    sitl = fly_session("sitl", str(binary), seed=args.seed)
    out = Path(args.out)
    cmd = "flyhil compare-fc " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    text = write_report(emu, sitl, out / "sitl", cmd)
    (out / "sitl-compare.md").write_text(text)
    print(text)
    return 0
