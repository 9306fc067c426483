"""The `flyhil` command. Each subcommand lives in its own module under harness/commands/."""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules under harness/commands/, each with add_parser(subparsers) that sets `func` on its parser.
COMMANDS = ("hover", "fc", "mocap", "fly", "collect", "train", "evaluate", "robustness", "reproduce", "pairs", "results")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flyhil", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"harness.commands.{name}").add_parser(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, ChildProcessError) as e:
        print(f"flyhil {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
