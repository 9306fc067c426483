"""How fast the command line answers: `flyhil --help` and each subcommand's `--help`, against its baseline, the
same process importing torch (what every `--help` paid when each subcommand module loaded its work at import).

Each runs in a fresh interpreter; their repeats alternate, so both see the same load. Prints the medians and the
median ratio.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

from harness.cli import COMMANDS

REPEATS = 5


def seconds(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    baseline = "import torch"
    for command in ("", *COMMANDS):
        argv = [command, "--help"] if command else ["--help"]
        code = f"import sys\nfrom harness.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass"
        runs = [(seconds(code), seconds(baseline)) for _ in range(REPEATS)]
        help_s = statistics.median(r[0] for r in runs)
        base_s = statistics.median(r[1] for r in runs)
        ratio = statistics.median(r[0] / r[1] for r in runs)
        name = f"flyhil {command} --help".replace("  ", " ")
        print(f"{name:30s} {help_s:.3f} s   import torch {base_s:.3f} s   ratio {ratio:.2f}")


if __name__ == "__main__":
    main()
