"""The nine yaw-disabled pairs of scenarios/fly_to_marker.toml flown by the committed MocapVel yaw-disabled
controller and the PID, on the emulated FC and on Betaflight 3.5.7's SITL (lockstep), with evaluate's own
run_job (its flight, judge and seeds); only the FC board differs. Writes docs/experiments/sitl/pairs.csv and
prints the Markdown table of docs/experiments/sitl.md.

    FLYHIL_SITL=/path/to/betaflight_SITL.elf .venv/bin/python docs/experiments/sitl_pairs.py
"""

from __future__ import annotations

import csv
import functools
import os
import sys
import time
from pathlib import Path

import harness.evaluate as ev
from harness.fc_sitl.backend import sitl_factory
from harness.scenarios import load_scenario

CONTROLLERS = ("models/mocapvel-yaw-off.pt", "pid")
OUT = Path(__file__).parent / "sitl" / "pairs.csv"


def main() -> int:
    sitl = os.environ.get("FLYHIL_SITL") or (sys.argv[1] if len(sys.argv) > 1 else None)
    sc = load_scenario("scenarios/fly_to_marker.toml")
    plain = ev.fly
    rows = []
    for backend in ("emulated", "sitl"):
        ev.fly = plain if backend == "emulated" else functools.partial(plain, fc_board=sitl_factory(sitl))
        for controller in CONTROLLERS:
            for job in ev.plan(sc, ["yaw_off"], ["mocapvel"], controller, 1, 0, None, [-1]):
                t = time.perf_counter()
                r = ev.run_job(job)
                rows.append({"backend": backend, "controller": controller, "pair": r.pair, "success": r.success,
                             "time_to_success_s": r.time_to_success_s,
                             "final_position_error_cm": r.final_position_error_cm, "disarmed": r.disarmed,
                             "error": r.error, "wall_s": round(time.perf_counter() - t, 1)})  # fmt: skip
                print(rows[-1], flush=True)
    ev.fly = plain
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(OUT, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print("| controller | FC | success | mean time to success (s) | mean final error, successes (cm) | per pair (cm) |")
    print("|---|---|---|---|---|---|")
    for controller in CONTROLLERS:
        for backend in ("emulated", "sitl"):
            rs = [r for r in rows if r["backend"] == backend and r["controller"] == controller]
            ok = [r for r in rs if r["success"]]
            tts = sum(r["time_to_success_s"] for r in ok) / len(ok) if ok else float("nan")
            fe = [r["final_position_error_cm"] for r in ok]  # NaN without success
            per = " ".join(f"{r['final_position_error_cm']:.1f}" if r["success"] else "fail" for r in rs)
            print(f"| {controller} | {backend} | {len(ok)}/{len(rs)} | {tts:.2f} | {sum(fe) / max(1, len(fe)):.1f} "
                  f"| {per} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
