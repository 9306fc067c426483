"""Real-time factor of the whole closed loop in lockstep, beside the sim + FC alone, measured in one run.

    python benchmarks/bench_loop.py [--seconds 10] [--repeats 3]

Prints one figure per line, medians over repeats:
  loop_realtime_factor X           sim, FC, IMU, mocap, drivers, streams, preprocessing and PID (MocapVel)
  loop_lidar_realtime_factor X     the same with the 24-sensor ToF ring on its I2C bus (LiDARVel)
  fc_realtime_factor Y             sim + FC + IMU only, as benchmarks/bench_fc.py measures it
  collect_realtime_factor Z        `flyhil collect` of PID episodes (MocapVel) on every core, beside one process;
                                   with the time 30 minutes of flight data take at that rate
Each flight is timed from the moment it is armed and airborne, so booting is not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.collection import collect
from harness.sim import Start
from harness.world import LockstepClock, World, WorldConfig
from learner.onboard.devices import DeviceConfig, open_devices
from learner.onboard.loop import LoopConfig, OnboardLoop
from learner.onboard.slot import make_controller
from learner.timing import STEP_S

sys.path.insert(0, str(Path(__file__).parent))
from bench_fc import bench_fc

GOAL = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # hover 1 m over the centre


def loop_rtf(config: str, seconds: float) -> float:
    cfg = LoopConfig(config=config)
    world = World(WorldConfig(tof_enabled=cfg.uses_tof), Start(position_m=(0.3, -0.3, None)), seed=1)
    clock = LockstepClock(world)
    devices = open_devices(DeviceConfig(), world.endpoints(), tof=cfg.uses_tof)
    loop = OnboardLoop(devices, clock, cfg, make_controller("pid", cfg.limits, seed=1))
    loop.boot()
    loop.arm()
    loop.fly(3.0, GOAL)  # take off
    t_sim, t0 = clock.now(), time.perf_counter()
    loop.fly(seconds, GOAL)
    rtf = (clock.now() - t_sim) / (time.perf_counter() - t0)
    devices.mocap.close()
    world.close()
    return rtf


def collect_rtf(workers: int, episodes: int = 4, seconds: float = 60.0) -> float:
    """Flight recorded per wall second, in episodes of the default minute: start-up, take-off, landing and
    writing included."""
    with tempfile.TemporaryDirectory() as folder:
        summary = collect(folder, "mocapvel", episodes * seconds / 60, episode_seconds=seconds, seed=1,
                          workers=workers)  # fmt: skip
    return summary.steps * STEP_S / summary.wall_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    loops, lidar, fcs, serial, parallel = [], [], [], [], []
    for _ in range(args.repeats):
        loops.append(loop_rtf("mocapvel", args.seconds))
        lidar.append(loop_rtf("lidarvel", args.seconds))
        fcs.append(bench_fc(repeats=3)[0])
        serial.append(collect_rtf(1))
        parallel.append(collect_rtf(cores))
    print(f"loop_realtime_factor {statistics.median(loops):.1f}")
    print(f"loop_lidar_realtime_factor {statistics.median(lidar):.1f}")
    print(f"fc_realtime_factor {statistics.median(fcs):.1f}")
    rtf = statistics.median(parallel)
    print(
        f"collect_realtime_factor {rtf:.1f} (workers {cores})  baseline_one_process {statistics.median(serial):.1f}"
        f"  thirty_minutes_s {1800 / rtf:.0f}"
    )


if __name__ == "__main__":
    main()
