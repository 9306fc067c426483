"""`flyhil hover`: fly the airframe open loop at its trimmed hover command and report where it ended up."""

from __future__ import annotations

import argparse
import math
import random
import time


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hover", help="open-loop hover at the trimmed hover command", description=__doc__)
    p.add_argument("--seconds", type=float, default=10.0, help="simulated flight time (default 10)")
    p.add_argument("--seed", type=int, default=0, help="draws the start pose when --start is not given")
    p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"), help="start position, cage frame, m")
    p.add_argument("--yaw-deg", type=float, help="start yaw (default: drawn from the seed)")
    p.add_argument("--soc", type=float, default=1.0, help="battery state of charge at the start, 0..1")
    p.add_argument("--dt", type=float, help="physics step, s (default: the sim's, SimConfig.dt_s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from harness.airframe import Overrides
    from harness.sim import Sim, SimConfig, Start, trim_hover_command

    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 3600):
        raise ValueError(f"--seconds {args.seconds!r} must be in (0, 3600]")
    rng = random.Random(args.seed)
    # The seed draws a start well inside the cage, 0.8 to 1.2 m up, facing anywhere.
    x, y, z = args.start or (rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(0.8, 1.2))
    yaw = math.radians(args.yaw_deg) if args.yaw_deg is not None else rng.uniform(-math.pi, math.pi)
    overrides = Overrides(soc=args.soc)
    dt = args.dt or SimConfig.dt_s
    sim = Sim(SimConfig(dt_s=dt))
    cmd = trim_hover_command(sim, overrides)
    start = Start(position_m=(x, y, z), rpy_rad=(0.0, 0.0, yaw), rotor_speed_rad_s=sim.hover_rotor_speed(overrides))
    sim.reset(start, overrides)
    steps = round(args.seconds / dt)
    u = (cmd, cmd, cmd, cmd)
    t0 = time.perf_counter()
    with tqdm(total=steps, desc="hover", unit="step", unit_scale=True, leave=False) as bar:
        for k in range(steps):
            sim.step(u)
            if k % 2000 == 1999:
                bar.update(2000)
    wall = time.perf_counter() - t0
    s = sim.state()
    roll, pitch, yaw_end = (math.degrees(a) for a in s.rpy_rad)
    print(f"hover command      {cmd:.4f} (all four motors, trimmed at state of charge {args.soc:.2f})")
    print(f"start position     x {x:+.3f}  y {y:+.3f}  z {z:+.3f} m, yaw {math.degrees(yaw):+.1f} deg")
    print(f"final position     x {s.position_m[0]:+.3f}  y {s.position_m[1]:+.3f}  z {s.position_m[2]:+.3f} m")
    print(f"final velocity     {s.velocity_mps[0]:+.3f} {s.velocity_mps[1]:+.3f} {s.velocity_mps[2]:+.3f} m/s")
    print(f"final attitude     roll {roll:+.2f}  pitch {pitch:+.2f}  yaw {yaw_end:+.2f} deg")
    print(f"battery            {s.battery_voltage_v:.3f} V at {s.battery_current_a:.2f} A, "
          f"{s.charge_used_ah * 1000:.1f} mAh used, state of charge {s.soc:.3f}")  # fmt: skip
    print(f"hover command now  {trim_hover_command(sim, Overrides(soc=s.soc)):.4f} (the drained battery needs more)")
    print(f"simulated          {s.t_s:.2f} s in {wall:.2f} s wall: real-time factor {s.t_s / wall:.1f}")
    return 0
