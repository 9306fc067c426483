"""Speed of the sim core against bare JSBSim on the same model, measured side by side in one run.

    python benchmarks/bench_sim.py [--seconds 5] [--repeats 7]

Prints one figure per line:
  sim_realtime_factor X         Sim.step + Sim.state every 2 kHz step (the I/O the flight controller does)
  jsbsim_bare_realtime_factor Y bare FGFDMExec.run() calls on the same loaded model, inputs set once
  sim_over_bare_ratio R         X / Y (goal: at least 0.5)
  reset_us U                    Sim.reset to a new pose, microseconds
Figures are medians over interleaved repeats, so that machine noise hits both sides alike.
"""

from __future__ import annotations

import argparse
import statistics
import time

from harness.sim import Sim, Start, trim_hover_command


def bare(sim: Sim, cmd: float, steps: int) -> float:
    sim.reset(Start(position_m=(0.0, 0.0, 1.2), rotor_speed_rad_s=sim.hover_rotor_speed()))
    for i in range(1, 5):
        sim.fdm[f"fcs/motor-cmd-{i}"] = cmd
    run = sim.fdm.run
    t0 = time.perf_counter()
    for _ in range(steps):
        run()
    return steps * sim.config.dt_s / (time.perf_counter() - t0)


def core(sim: Sim, cmd: float, steps: int) -> float:
    sim.reset(Start(position_m=(0.0, 0.0, 1.2), rotor_speed_rad_s=sim.hover_rotor_speed()))
    u = (cmd, cmd, cmd, cmd)
    step, state = sim.step, sim.state
    t0 = time.perf_counter()
    for _ in range(steps):
        step(u)
        state()
    return steps * sim.config.dt_s / (time.perf_counter() - t0)


def reset_us(sim: Sim, n: int = 2000) -> float:
    starts = [Start(position_m=(0.1 * (i % 10) - 0.5, 0.0, 1.0), rpy_rad=(0.0, 0.0, 0.01 * i)) for i in range(n)]
    t0 = time.perf_counter()
    for s in starts:
        sim.reset(s)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per repeat")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    sim = Sim()
    cmd = trim_hover_command(sim)
    steps = round(args.seconds / sim.config.dt_s)
    bare_rtf, core_rtf = [], []
    for _ in range(args.repeats):
        bare_rtf.append(bare(sim, cmd, steps))
        core_rtf.append(core(sim, cmd, steps))
    x, y = statistics.median(core_rtf), statistics.median(bare_rtf)
    print(f"sim_realtime_factor {x:.1f}")
    print(f"jsbsim_bare_realtime_factor {y:.1f}")
    print(f"sim_over_bare_ratio {x / y:.2f}")
    print(f"reset_us {statistics.median(reset_us(sim) for _ in range(3)):.1f}")


if __name__ == "__main__":
    main()
