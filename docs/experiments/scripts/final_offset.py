"""Where a learnt controller's final offset comes from, read from `flyhil evaluate` recordings alone
(docs/experiments/final-offset.md). For each recording, over the last second of the flight (the judge's final-error
window after a success, harness/metrics.py), the mean of each vector (cage frame, cm):

  offset   truth - goal                 the final offset the judge measures (its |.| mean: `error`)
  belief   truth - read-out             minus the filter's read-out error
  settle   read-out - goal seen         where the policy holds the drone in its own belief, from the goal it is handed
  trim     goal seen - goal             minus the trim

offset = belief + settle + trim, exactly, at every step. Also: the trim's gate (share of the second it integrated),
and the policy's perceived offset, |goal seen - position| from its relative-goal features (the mocap's position
where relative_position is "mocap", else the read-out's). A model with no readout (the paper preset's reward
head) has the error alone.

    .venv/bin/python docs/experiments/scripts/final_offset.py DIR/recordings [DIR/recordings ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from harness.recording import read_recording

WINDOW_S = 1.0


def series(d: dict, entity: str) -> tuple[np.ndarray, np.ndarray]:
    cols = d[entity]
    return np.array(cols["flight_time"]), np.array(cols["Scalars:scalars"], np.float64)


def flight(path: Path) -> dict:
    d = read_recording(path)
    t, err = series(d, "error/position_m")
    end = t[-1]
    keep = t > end - WINDOW_S + 1e-9
    if "flight_time" not in d["belief/position/x"]:  # a model with no readout (the paper preset's): the error alone
        nan = np.full(3, np.nan)
        return {"flight": path.stem, "end_s": end, "error": 100.0 * err[keep, 0].mean(), "offset": nan,
                "belief": nan, "settle": nan, "trim": nan, "gate": np.nan, "perceived": np.nan}  # fmt: skip
    tb, _ = series(d, "belief/position/x")
    kb = tb > end - WINDOW_S + 1e-9
    truth = np.stack([series(d, f"belief/position/{a}")[1][kb, 0] for a in "xyz"], 1)
    readout = np.stack([series(d, f"belief/position/{a}")[1][kb, 1] for a in "xyz"], 1)
    goal = np.stack([series(d, f"belief/goal/{a}")[1][kb, 0] for a in "xyz"], 1)
    seen = np.stack([series(d, f"belief/goal/{a}")[1][kb, 1] for a in "xyz"], 1)
    gate = series(d, "trim/gate")[1][kb, 0]
    relative = series(d, "belief/relative_goal")[1][kb, :3]
    cm = 100.0
    return {
        "flight": path.stem,
        "end_s": end,
        "error": cm * err[keep, 0].mean(),
        "offset": cm * (truth - goal).mean(0),
        "belief": cm * (truth - readout).mean(0),
        "settle": cm * (readout - seen).mean(0),
        "trim": cm * (seen - goal).mean(0),
        "gate": gate.mean(),
        "perceived": cm * np.linalg.norm(relative, axis=1).mean(),
    }


def vec(v: np.ndarray) -> str:
    return f"({v[0]:+5.1f} {v[1]:+5.1f} {v[2]:+5.1f}) |{np.linalg.norm(v):4.1f}|"


def main(folders: list[str]) -> None:
    for folder in folders:
        rows = [flight(p) for p in sorted(Path(folder).glob("*.rrd"))]
        print(f"## {folder}")
        print(f"{'flight':28s} {'end s':>5s} {'error':>5s}  {'offset = truth - goal':26s} "
              f"{'belief = truth - readout':26s} {'settle = readout - seen':26s} {'trim = seen - goal':26s} "
              f"{'gate':>4s} {'perceived':>9s}")  # fmt: skip
        for r in rows:
            print(f"{r['flight']:28s} {r['end_s']:5.2f} {r['error']:5.1f}  {vec(r['offset']):26s} "
                  f"{vec(r['belief']):26s} {vec(r['settle']):26s} {vec(r['trim']):26s} {r['gate']:4.2f} "
                  f"{r['perceived']:9.1f}")  # fmt: skip
        med = {k: np.median([np.linalg.norm(r[k]) for r in rows]) for k in ("offset", "belief", "settle", "trim")}
        print(f"median |.| cm: error {np.median([r['error'] for r in rows]):.1f}, "
              + ", ".join(f"{k} {v:.1f}" for k, v in med.items())
              + f"; gate {np.median([r['gate'] for r in rows]):.2f}; perceived "
              f"{np.median([r['perceived'] for r in rows]):.1f}")  # fmt: skip
        print()


if __name__ == "__main__":
    main(sys.argv[1:])
