"""`flyhil collect`: fly the PID exploration controller and record episodes for training (the paper's
"Data Collection")."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from harness.commands.evaluate import add_address_option
from learner.onboard.streams import CONFIGS
from learner.timing import STEP_S


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="record PID exploration flights", description=__doc__)
    p.add_argument("--minutes", type=float, default=1.0, help="flight time to record (default 1)")
    p.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel", help="drone configuration")
    p.add_argument("--out", type=Path, required=True, help="data folder (episodes + index.json)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-seconds", type=float, default=60.0, help="length of one episode (default 60)")
    p.add_argument("--yaw", choices=("off", "on"), default="off", help="yaw actuation (default off)")
    p.add_argument("--controller", default="explore", help="'explore' (PID), 'pid' or a checkpoint")
    p.add_argument("--goal-seconds", type=float, default=0.0,
                   help="a learnt controller gets a new goal about this often (default 0: one an episode)")  # fmt: skip
    p.add_argument("--randomise", type=Path, help="domain randomisation TOML ([randomisation] ranges)")
    p.add_argument("--devices", type=Path, metavar="TOML",
                   help="a device file naming the real endpoints; by default every one is emulated")  # fmt: skip
    p.add_argument("--record", type=Path, metavar="DIR",
                   help="also write a rerun recording of each episode flown into DIR (<episode>.rrd)")  # fmt: skip
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="processes flying episodes side by side (default: all cores); same data")  # fmt: skip
    add_address_option(p, "episodes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harness.collection import collect
    from harness.commands.evaluate import check_checkpoint, check_controller_spec, check_out_dir
    from harness.randomisation import load_randomisation
    from learner.onboard.devices import load_device_config

    check_controller_spec(args.controller)  # before the first episode, not in it
    check_checkpoint(args.controller, [args.config], {args.yaw: args.yaw == "on"}, option="--yaw")
    check_out_dir(args.out)
    if args.record is not None:
        check_out_dir(args.record, option="--record")

    randomisation = load_randomisation(args.randomise) if args.randomise else None
    devices = load_device_config(args.devices) if args.devices else None
    summary = collect(args.out, args.config, args.minutes, args.controller, args.seed, args.episode_seconds,
                      args.yaw == "on", randomisation=randomisation, workers=args.workers,
                      goal_seconds=args.goal_seconds, devices=devices, record_dir=args.record,
                      address=args.address)  # fmt: skip
    flown = summary.steps * STEP_S
    print(f"episodes written   {summary.written} to {args.out} ({summary.indexed} in its index)")
    print(f"flight recorded    {flown / 60:.2f} min, {summary.steps} steps of 72 ms")
    if summary.written:
        print(f"mean reward        {summary.mean_reward:.3f} per step")
    print(f"degraded episodes  {summary.degraded} (stale streams or a controller fault forced a hover or landing)")
    print(f"wall time          {summary.wall_s:.1f} s: {flown / max(summary.wall_s, 1e-9):.1f} x real time")
    if args.record is not None:
        print(f"recordings         {args.record}/<episode>.rrd (rerun FILE.rrd)")
    return 0
