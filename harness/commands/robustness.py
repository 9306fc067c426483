"""`flyhil robustness`: fly a controller through the fault scenarios and write the robustness table."""

from __future__ import annotations

import argparse
from pathlib import Path

from harness.commands.evaluate import (
    add_flight_options,
    check_checkpoint,
    check_out_dir,
    comma_list,
    command_line,
    configs_of,
    fly_and_report,
    narrow,
)
from learner.paths import data_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robustness", help="fly the fault scenarios and write the robustness table",
                       description=__doc__)  # fmt: skip
    add_flight_options(p)
    p.add_argument(
        "--faults",
        action="append",
        metavar="FILES",
        help="fault scenario files, comma separated, or the option repeated (default: scenarios/faults/*)",
    )
    p.add_argument("--setting", default="yaw_off", help="setting(s) of the base file, comma separated")
    p.set_defaults(func=run)


def fault_files(groups: list[str] | None) -> list[Path]:
    """The files of every --faults given (each comma separated), or every file of scenarios/faults/."""
    if groups is not None:
        return [Path(f) for f in comma_list(",".join(groups), "--faults")]
    files = sorted((data_dir("scenarios") / "faults").glob("*.toml"))
    if not files:
        raise ValueError("no fault scenario files in scenarios/faults/")
    return files


def run(args: argparse.Namespace) -> int:
    from harness.robustness import fault_jobs, write_robustness

    configs = configs_of(args)
    files = fault_files(args.faults)
    settings = comma_list(args.setting, "--setting")
    from harness.scenarios import load_scenario

    yaw = {s: sc.settings[s].yaw for sc in map(load_scenario, files) for s in settings if s in sc.settings}
    check_checkpoint(args.controller, configs, yaw)
    check_out_dir(args.out)
    jobs = narrow(fault_jobs(files, settings, configs, args.controller, args.repeat, args.seed, None, args.time_limit),
                  args)  # fmt: skip
    return fly_and_report(jobs, args, lambda results, wall: write_robustness(
        args.out, results, args.controller, command_line(), wall))  # fmt: skip
