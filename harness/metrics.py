"""Judging a flight: success, time to success and final error, from a trajectory sampled at the 72 ms steps.

Pure functions of (t, position, yaw) against a goal, so that the rules can be checked by hand (tests/test_scenarios.py).
A sample counts as inside when its position error is at most the radius (and, with yaw, its wrapped yaw
error at most the angle). Success is the first run of inside samples that spans success_hold_s; its start
is the time to success. The final error is the mean over the samples in the final_error_s after the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.scenarios import Rules


@dataclass(frozen=True)
class Outcome:
    success: bool
    time_to_success_s: float  # NaN without success
    final_position_error_cm: float  # NaN without success (or without the second after it)
    final_yaw_error_deg: float  # NaN without success or without yaw
    done_at_s: float  # when the verdict is complete: the end of the final-error second, or the last sample


def errors(position: np.ndarray, yaw: np.ndarray, goal: np.ndarray, goal_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and absolute wrapped yaw error (rad), per sample."""
    pos_err = np.linalg.norm(np.asarray(position) - goal, axis=-1)
    yaw_err = np.abs((np.asarray(yaw) - goal_yaw + math.pi) % (2 * math.pi) - math.pi)
    return pos_err, yaw_err


def judge(t: np.ndarray, position: np.ndarray, yaw: np.ndarray, goal, goal_yaw: float, rules: Rules,
          with_yaw: bool) -> Outcome:  # fmt: skip
    t = np.asarray(t, dtype=float)
    pos_err, yaw_err = errors(position, yaw, np.asarray(goal, dtype=float), goal_yaw)
    inside = pos_err <= rules.success_radius_m + 1e-12
    if with_yaw:
        inside &= yaw_err <= math.radians(rules.success_yaw_deg) + 1e-12
    run_start = None
    for i, ok in enumerate(inside):
        if not ok:
            run_start = None
            continue
        if run_start is None:
            run_start = i
        if t[i] - t[run_start] >= rules.success_hold_s - 1e-9:
            t_success, t_window_end = t[run_start], t[i]
            after = (t > t_window_end + 1e-9) & (t <= t_window_end + rules.final_error_s + 1e-9)
            complete = t[-1] >= t_window_end + rules.final_error_s - 1e-9
            if not (after.any() and complete):
                return Outcome(True, float(t_success), math.nan, math.nan, float(t_window_end + rules.final_error_s))
            return Outcome(
                True,
                float(t_success),
                float(pos_err[after].mean() * 100),
                float(np.degrees(yaw_err[after].mean())) if with_yaw else math.nan,
                float(t_window_end + rules.final_error_s),
            )
    return Outcome(False, math.nan, math.nan, math.nan, float(t[-1]) if len(t) else 0.0)
