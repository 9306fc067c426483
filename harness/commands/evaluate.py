"""`flyhil evaluate`: fly a controller through a scenario file's start/goal pairs and write the report."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from learner.onboard.slot import RELATIVE_POSITIONS, TRIM_SOURCES
from learner.onboard.streams import CONFIGS

if TYPE_CHECKING:
    from harness.evaluate import Job


def add_flight_options(p: argparse.ArgumentParser) -> None:
    """The options every scenario-flying command shares (evaluate, robustness)."""
    p.add_argument("--controller", default="pid", help="'pid' or a learnt controller's checkpoint")
    p.add_argument("--config", default="mocapvel", help=f"drone configuration(s), comma separated: {sorted(CONFIGS)}")
    p.add_argument("--out", type=Path, required=True, help="report folder")
    p.add_argument("--repeat", type=int, default=1, help="flights per pair, each with its own seed")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: all cores)")
    p.add_argument("--time-limit", type=float, help="override the scenario's time limit, s")
    p.add_argument("--pairs", type=int, help="fly only the first N pairs of each setting (a quick look)")
    p.add_argument("--randomise", type=Path, help="domain randomisation TOML: each flight's airframe drawn from it")
    p.add_argument("--trim", choices=TRIM_SOURCES, default="auto",
                   help="a learnt controller's goal trim source; 'off': none (its relative goal still takes the "
                        "measured position, see --relative-position)")  # fmt: skip
    p.add_argument("--relative-position", choices=RELATIVE_POSITIONS, default="auto",
                   help="where a learnt controller's relative goal takes the drone's position from: the mocap's "
                        "measurement (auto, where the configuration has one) or the filter's readout")  # fmt: skip
    p.add_argument("--policy-alone", action="store_true",
                   help="the paper's method: no goal trim and no measured position around the filter (the same "
                        "as --trim off --relative-position readout)")  # fmt: skip
    p.add_argument("--devices", type=Path, metavar="TOML",
                   help="a device file (as learner/configs/drone.toml): which endpoints are real; by default "
                        "every one is emulated")  # fmt: skip


def comma_list(text: str, option: str) -> list[str]:
    """The items of a comma-separated option, stripped, empty ones dropped ("a, b," -> ["a", "b"]); none at all
    is an error, where it would otherwise plan no flights and write an empty report."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise ValueError(f"{option} {text!r}: names nothing")
    return items


def configs_of(args: argparse.Namespace) -> list[str]:
    """The drone configurations of --config, once the shared flight options have been checked."""
    from harness.tof.layout import load_layout
    from learner.onboard.control import ControlLimits
    from learner.onboard.devices import load_device_config
    from learner.onboard.slot import TrimConfig, make_controller

    if args.policy_alone:
        if (args.trim, args.relative_position) not in (("auto", "auto"), ("off", "readout")):
            raise ValueError("--policy-alone sets --trim off and --relative-position readout: give neither")
        args.trim, args.relative_position = "off", "readout"
    if args.devices is not None:
        load_device_config(args.devices)  # a bad device file fails here, not in every worker
    try:  # a bad spec or file fails here, not in every flight
        trim = TrimConfig(source=args.trim, relative_position=args.relative_position)
        make_controller(args.controller, ControlLimits(), args.seed, trim, load_layout())
    except (ImportError, AttributeError) as e:
        raise ValueError(f"--controller {args.controller!r}: {e}") from e
    configs = comma_list(args.config, "--config")
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        raise ValueError(f"--config {bad} unknown; known: {sorted(CONFIGS)}")
    if not 1 <= args.repeat <= 100:
        raise ValueError(f"--repeat {args.repeat} must be 1..100")
    return configs


def narrow(jobs: list[Job], args: argparse.Namespace) -> list[Job]:
    """--pairs, --randomise, --trim, --relative-position and --devices applied to planned jobs."""
    from harness.randomisation import load_randomisation

    if args.pairs is not None:
        jobs = [j for j in jobs if j.pair < args.pairs]
    if args.randomise is not None:
        load_randomisation(args.randomise)  # a bad file fails here, not in every worker
        jobs = [replace(j, randomise=str(args.randomise)) for j in jobs]
    devices = str(args.devices) if args.devices is not None else None
    return [replace(j, trim=args.trim, relative_position=args.relative_position, devices=devices) for j in jobs]


def fly_and_report(jobs: list[Job], args: argparse.Namespace, write: Callable[[list, float], Path]) -> int:
    """Fly the jobs over --workers processes, then `write(results, wall_s)` the report, and say where it is."""
    from harness.evaluate import run_all

    t0 = time.perf_counter()
    results = run_all(jobs, args.workers)
    wall = time.perf_counter() - t0
    report = write(results, wall)
    print(f"flights            {len(results)} ({sum(r.success for r in results)} successful) in {wall:.0f} s")
    print(f"report             {report}")
    return 0


def command_line() -> str:
    return "flyhil " + shlex.join(sys.argv[1:]) if sys.argv[0].endswith("flyhil") else shlex.join(sys.argv)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="fly the scenarios and write the paper-style report", description=__doc__)
    add_flight_options(p)
    p.add_argument("--scenarios", default="scenarios/fly_to_marker.toml", help="scenario file")
    p.add_argument("--setting", default="all", help="setting(s) of the file, comma separated, or 'all'")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harness.evaluate import plan
    from harness.report import write_report
    from harness.scenarios import load_scenario

    configs = configs_of(args)
    scenario = load_scenario(args.scenarios)
    if args.time_limit is not None:
        scenario = replace(scenario, rules=replace(scenario.rules, time_limit_s=args.time_limit))
    settings = list(scenario.settings) if args.setting == "all" else comma_list(args.setting, "--setting")
    jobs = narrow(plan(scenario, settings, configs, args.controller, args.repeat, args.seed,
                       str(args.out / "recordings")), args)  # fmt: skip
    return fly_and_report(jobs, args, lambda results, wall: write_report(
        args.out, results, scenario, settings, configs, args.controller, command_line(), wall, args.trim))  # fmt: skip
