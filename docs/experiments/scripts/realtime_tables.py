"""The tables of docs/experiments/realtime.md: each realtime row (an `flyhil evaluate --realtime` folder under
/work/rt/<row>/) beside its committed lockstep row (results/<lockstep row>/results.csv), and the wall-clock
figures from each realtime folder's timing.json.

    .venv/bin/python docs/experiments/scripts/realtime_tables.py /work/rt
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
ROWS = {  # realtime folder -> (label, committed lockstep row)
    "mocapvel-yaw-off-trim-auto": ("MocapVel, yaw off, models/mocapvel-yaw-off.pt", "mocapvel-yaw-off-trim-auto"),
    "mocap-yaw-off-trim-auto": ("Mocap, yaw off, models/mocap-yaw-off.pt", "mocap-yaw-off-trim-auto"),
    "lidarvel-yaw-off-trim-auto": ("LiDARVel, yaw off, models/lidarvel-yaw-off.pt", "lidarvel-yaw-off-trim-auto"),
    "lidar-yaw-off-trim-auto": ("LiDAR, yaw off, models/lidar-yaw-off.pt", "lidar-yaw-off-trim-auto"),
    "pid-yaw-off": ("PID (MocapVel), yaw off", "pid-mocapvel-yaw-off"),
    "at-85ms/lidarvel-yaw-off-trim-auto": (
        "LiDARVel, yaw off, at the 85.7 ms ToF default (as committed)",
        "lidarvel-yaw-off-trim-auto",
    ),
    "mocapvel-yaw-on-trim-auto": ("MocapVel, yaw on, models/mocapvel-yaw-on.pt", "mocapvel-yaw-on-trim-auto"),
    "mocap-yaw-on-trim-auto": ("Mocap, yaw on, models/mocap-yaw-on.pt", "mocap-yaw-on-trim-auto"),
}


def committed(row: str) -> str:
    """results/<row>/results.csv as committed at HEAD (the working tree's may be a row being re-flown)."""
    return subprocess.run(["git", "show", f"HEAD:results/{row}/results.csv"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout  # fmt: skip


def figures(text: str) -> str:
    rows = list(csv.DictReader(io.StringIO(text)))
    ok = [r for r in rows if r["success"] == "True"]

    def ms(key: str) -> str:
        xs = np.array([float(r[key]) for r in ok])
        xs = xs[np.isfinite(xs)]
        return f"{xs.mean():.2f} ± {xs.std():.2f}" if len(xs) else "–"

    walls = sum(r["hit_wall"] == "True" for r in rows)
    errors = sum(bool(r["error"]) for r in rows)
    return (
        f"{100 * len(ok) / len(rows):.0f}% ({len(ok)}/{len(rows)}) | {ms('time_to_success_s')} | "
        f"{ms('final_position_error_cm')} | {ms('final_yaw_error_deg')} | {walls} | {errors}"
    )


def main(rt: Path) -> None:
    print(
        "| row | mode | success | time to success [s] | final position error [cm] | final yaw error [deg] "
        "| wall hits | errors |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, (label, lockstep) in ROWS.items():
        if not (rt / name / "results.csv").is_file():
            continue
        fresh = rt / "lockstep" / name / "results.csv"  # flown here at this checkout's code, where present
        where = "lockstep (here)" if fresh.is_file() else "lockstep (committed)"
        print(f"| {label} | {where} | {figures(fresh.read_text() if fresh.is_file() else committed(lockstep))} |")
        print(f"| | real time | {figures((rt / name / 'results.csv').read_text())} |")
    print()
    keys = (
        "period_jitter",
        "tick_late",
        "step_work",
        "tof_poll",
        "msp_rtt",
        "msp_reply",
        "age_mocap_pose",
        "age_imu_attitude",
        "age_lidar",
    )
    print("| row | " + " | ".join(keys) + " | overruns | ticks a tick late | MSP unanswered | world lag max [ms] |")
    print("|---|" + "---|" * (len(keys) + 4))
    for name, (label, _) in ROWS.items():
        path = rt / name / "timing.json"
        if not path.is_file():
            continue
        flights = json.loads(path.read_text())

        def worst(key: str, flights: list = flights) -> str:
            stats = [f["timing"].get(key) or {} for f in flights]
            stats = [s for s in stats if s.get("n")]
            if not stats:
                return "–"
            p50 = np.median([s["p50"] for s in stats])
            p99 = np.median([s["p99"] for s in stats])
            return f"{p50:.1f} / {p99:.1f} / {max(s['max'] for s in stats):.1f}"

        over = sum(f["timing"].get("overruns", 0) for f in flights)
        steps = sum((f["timing"].get("step_work") or {}).get("n", 0) for f in flights)
        missed = sum(f["timing"].get("missed_ticks", 0) for f in flights)
        ticks = sum((f["timing"].get("tick_late") or {}).get("n", 0) for f in flights)
        unanswered = np.mean([f["timing"].get("msp_unanswered", 0.0) for f in flights]) * 100
        lag = max(f.get("world_lag_s") or 0.0 for f in flights) * 1000
        print(
            f"| {label} | "
            + " | ".join(worst(k) for k in keys)
            + f" | {over}/{steps} | {missed}/{ticks} | {unanswered:.1f} % | {lag:.0f} |"
        )


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "/work/rt"))
