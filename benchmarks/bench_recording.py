"""What a flight's rerun recording costs: the same short `flyhil evaluate` flight (harness.evaluate.run_job, the
first pair of yaw_off) with the recording on (harness/recording.py: truth, belief, imagined fan, ToF rays, loop
view, saved with its blueprint) and off, alternating in one process so both see the same load, for a committed
LiDARVel and a committed Mocap controller. Prints the median wall time of each and the median of the pairs'
ratios (on / off); the budget is 1.10.

    .venv/bin/python benchmarks/bench_recording.py [--repeats 5] [--seconds 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace

from harness.evaluate import plan, run_job
from harness.scenarios import load_scenario

ROWS = (("models/lidarvel-yaw-off.pt", "lidarvel"), ("models/mocap-yaw-off.pt", "mocap"))


def seconds(job) -> float:
    t0 = time.perf_counter()
    result = run_job(job)
    if result.error:
        raise RuntimeError(result.error)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=5.0, help="flight time limit (default 5 s)")
    args = ap.parse_args()
    scenario = load_scenario("scenarios/fly_to_marker.toml")
    with tempfile.TemporaryDirectory() as out:
        for controller, config in ROWS:
            job = replace(plan(scenario, ["yaw_off"], [config], controller, 1, 0, None)[0], time_limit_s=args.seconds)
            on, off = replace(job, record_dir=out), job
            seconds(on)  # warm: imports, the checkpoint's first load, torch's first calls
            runs = []
            for k in range(args.repeats):  # alternate which goes first, so neither always follows the other
                pair = (seconds(on), seconds(off)) if k % 2 == 0 else tuple(reversed((seconds(off), seconds(on))))
                runs.append(pair)
            on_s = statistics.median(r[0] for r in runs)
            off_s = statistics.median(r[1] for r in runs)
            ratio = statistics.median(r[0] / r[1] for r in runs)
            print(f"{config:9s} {args.seconds:g} s flight   recording on {on_s:.3f} s   off {off_s:.3f} s   "
                  f"ratio {ratio:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
