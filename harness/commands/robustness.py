"""`flyhil robustness`: fly a controller through the fault scenarios and write the robustness table."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from harness.evaluate import run_all
from harness.robustness import fault_jobs, write_robustness
from learner.paths import data_dir
from learner.streams import CONFIGS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robustness", help="fly the fault scenarios and write the robustness table",
                       description=__doc__)  # fmt: skip
    p.add_argument("--controller", default="pid", help="'pid' or a learnt controller's checkpoint")
    p.add_argument("--config", default="mocapvel", help=f"drone configuration(s), comma separated: {sorted(CONFIGS)}")
    p.add_argument("--faults", default="", help="fault scenario files, comma separated (default: scenarios/faults/*)")
    p.add_argument("--setting", default="yaw_off", help="setting(s) of the base file, comma separated")
    p.add_argument("--out", type=Path, required=True, help="report folder")
    p.add_argument("--repeat", type=int, default=1, help="flights per pair, each with its own seed")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: all cores)")
    p.add_argument("--time-limit", type=float, help="override the scenarios' time limit, s")
    p.add_argument("--pairs", type=int, help="fly only the first N pairs of each setting (a quick look)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    configs = [c.strip() for c in args.config.split(",") if c.strip()]
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        raise ValueError(f"--config {bad} unknown; known: {sorted(CONFIGS)}")
    files = ([Path(f.strip()) for f in args.faults.split(",") if f.strip()] if args.faults
             else sorted((data_dir("scenarios") / "faults").glob("*.toml")))  # fmt: skip
    if not files:
        raise ValueError("no fault scenario files")
    settings = [s.strip() for s in args.setting.split(",") if s.strip()]
    jobs = fault_jobs(files, settings, configs, args.controller, args.repeat, args.seed, None, args.time_limit)
    if args.pairs is not None:
        jobs = [j for j in jobs if j.pair < args.pairs]
    t0 = time.perf_counter()
    results = run_all(jobs, args.workers)
    wall = time.perf_counter() - t0
    command = "flyhil " + shlex.join(sys.argv[1:]) if sys.argv[0].endswith("flyhil") else shlex.join(sys.argv)
    report = write_robustness(args.out, results, args.controller, command, wall)
    print(f"flights            {len(results)} ({sum(r.success for r in results)} successful) in {wall:.0f} s")
    print(f"report             {report}")
    return 0
