"""`flyhil fly`: one flight of a controller towards a goal marker, in lockstep or in real time.

In lockstep (the default) the onboard loop runs in this process on the world's emulated endpoints, as fast
as the CPU allows. With --realtime the onboard stack runs as a separate OS process (`python -m
learner.onboard`, the program the drone runs), talking to this one only through a pty for the FC's UART and
a UDP port for the motion capture and, for the LiDAR configurations, a TCP port serving the ToF ring's I2C bus
and XSHUT lines (harness/i2c/server.py): the "unchanged on the drone" claim, tested. It prints the flight's
wall-clock figures too (loop jitter, MSP round trip, stream ages, overruns).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from learner.onboard.slot import TRIM_SOURCES
from learner.onboard.streams import CONFIGS

if TYPE_CHECKING:
    import numpy as np

    from harness.sim import Start
    from learner.onboard.loop import LoopConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly one controller towards a goal marker", description=__doc__)
    p.add_argument("--controller", default="pid", help="'pid', 'explore' or a learnt controller's checkpoint")
    p.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--start", type=float, nargs=2, default=(0.5, -0.5), metavar=("X", "Y"), help="on the floor")
    p.add_argument("--goal", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="the goal marker; the drone hovers 1 m above it")  # fmt: skip
    p.add_argument("--yaw", choices=("off", "on"), default="off")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trim", choices=TRIM_SOURCES, default="auto", help="a learnt controller's goal trim")
    p.add_argument("--realtime", action="store_true", help="onboard stack in its own process, wall-clock time")
    p.add_argument("--backend", choices=("emulated", "sitl"), default="emulated",
                   help="the flight controller: the emulated Betaflight 3.5.7, or its SITL build")  # fmt: skip
    p.add_argument("--sitl", metavar="PATH", help="the Betaflight 3.5.7 SITL binary (default: $FLYHIL_SITL)")
    p.add_argument("--devices", type=Path, metavar="TOML",
                   help="a device file naming the real endpoints (lockstep); default: all emulated")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from harness.cage import CageConfig
    from harness.commands.evaluate import check_checkpoint, check_controller_spec
    from harness.flight import fly
    from harness.sim import Start
    from learner.onboard.control import ControlLimits
    from learner.onboard.devices import load_device_config
    from learner.onboard.loop import HOVER_HEIGHT_M, LoopConfig
    from learner.onboard.slot import TrimConfig

    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 3600):
        raise ValueError(f"--seconds {args.seconds!r} must be in (0, 3600]")
    check_controller_spec(args.controller)
    check_checkpoint(args.controller, [args.config], {args.yaw: args.yaw == "on"}, option="--yaw")
    goal_at = (args.goal[0], args.goal[1], args.goal[2] + HOVER_HEIGHT_M)
    if not CageConfig().contains(goal_at):
        raise ValueError(f"--goal {' '.join(map(str, args.goal))}: the hover point {goal_at} is outside the cage "
                         f"{CageConfig().bounds}")  # fmt: skip
    if args.backend == "sitl" and args.realtime:
        raise ValueError("--backend sitl flies in lockstep (the time shim); --realtime is for the emulated FC")
    if args.devices is not None and args.realtime:
        raise ValueError("--devices is for lockstep flights: --realtime writes the onboard process's own device file")
    devices = load_device_config(args.devices) if args.devices is not None else None
    loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=args.yaw == "on"),
                             trim=TrimConfig(source=args.trim))  # fmt: skip
    start = Start(position_m=(*args.start, None))
    goal = np.array([*args.goal[:2], args.goal[2] + HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
    t0 = time.perf_counter()
    if args.realtime:
        summary = fly_realtime(args, loop_config, start, goal)
        if not summary.get("ok"):
            print(f"flyhil fly: the onboard process failed: {summary.get('error')}", file=sys.stderr)
            return 1
        final = np.array(summary["final_position_m"])
        steps, fc = summary["steps"], summary["fc"]
    else:
        fc_board = None
        if args.backend == "sitl":
            from harness.fc_sitl.backend import sitl_factory

            fc_board = sitl_factory(args.sitl)
        flight = fly(args.controller, loop_config, start, goal, args.seconds, args.seed, devices=devices,
                     fc_board=fc_board)  # fmt: skip
        final, steps, fc = flight.records[-1].position, len(flight.records), flight.fc_identity
    wall = time.perf_counter() - t0
    target = goal[:3]
    print(f"flight controller  {fc}")
    print(f"mode               {'real time, onboard stack in its own process' if args.realtime else 'lockstep'}")
    print(f"steps flown        {steps} of 72 ms")
    print(f"final position     x {final[0]:+.3f}  y {final[1]:+.3f}  z {final[2]:+.3f} m")
    print(f"error to target    {np.linalg.norm(final - target) * 100:.1f} cm (target 1 m above the marker)")
    print(f"wall time          {wall:.1f} s")
    if args.realtime:
        for line in timing_lines(summary):
            print(line)
        if summary.get("tof_faults"):
            print(f"ToF faults         {len(summary['tof_faults'])}: {summary['tof_faults'][0]}")
    return 0


def fly_realtime(args: argparse.Namespace, loop_config: LoopConfig, start: Start, goal: np.ndarray) -> dict:
    """The onboard program in its own process (harness/realtime.py); its JSON summary."""
    from harness.realtime import fly_realtime as fly_in_process

    flight = fly_in_process(args.controller, loop_config, start, goal, args.seconds, args.seed)
    if not flight.summary.get("ok") and flight.stderr.strip():
        print(flight.stderr.strip()[-2000:], file=sys.stderr)
    return flight.summary


def timing_lines(summary: dict) -> list[str]:
    """The wall-clock figures of a real-time flight's summary, one line each."""
    t = summary.get("timing") or {}

    def fig(key: str) -> str:
        s = t.get(key) or {}
        return f"p50 {s['p50']:.2f}  p99 {s['p99']:.2f}  max {s['max']:.2f} ms" if s.get("n") else "none"

    lines = [f"loop period jitter {fig('period_jitter')}", f"tick lateness      {fig('tick_late')}",
             f"step work          {fig('step_work')}", f"ToF read           {fig('tof_poll')}",
             f"MSP round trip     {fig('msp_rtt')} (probe)",
             f"MSP reply filed    {fig('msp_reply')} after its request",
             f"MSP unanswered     {100 * t.get('msp_unanswered', 0.0):.1f} % of requests"]  # fmt: skip
    lines += [f"age {k[4:]:<14} {fig(k)}" for k in t if k.startswith("age_")]
    lines.append(f"overruns           {t.get('overruns', 0)} steps past the next tick, {t.get('missed_ticks', 0)} "
                 "ticks woken a whole tick late")  # fmt: skip
    return lines
