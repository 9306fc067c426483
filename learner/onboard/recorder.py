"""The flight recorder: an episode of the onboard loop's step records and raw streams, as one Episode file.

The reward is the paper's, from the mocap truth the loop saw at each step (learner/model/reward.py). The episode is
written in one atomic step when it ends (learner/onboard/episode.py), so a kill -9 mid-flight loses that episode
only, never one written before it.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

from learner.model.reward import reward
from learner.onboard.episode import Episode
from learner.onboard.loop import OnboardLoop, StepRecord
from learner.onboard.preprocess import yaw_of


def code_version() -> str:
    """The git commit of the code, with '+dirty' for uncommitted changes; 'unknown' outside a checkout."""
    here = Path(__file__).parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if rev.returncode != 0:
        return "unknown"
    return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def episode_from_flight(
    name: str, loop: OnboardLoop, records: list[StepRecord], seed: int, yaw_enabled: bool, meta: dict
) -> Episode:
    """Only steps with a mocap truth make it in (the very first steps of a flight may lack one)."""
    records = [r for r in records if np.all(np.isfinite(r.position))]
    if not records:
        raise ValueError(f"{name}: the flight has no step with a motion-capture pose")
    goal = np.stack([r.goal for r in records]).astype(np.float32)
    position = np.stack([r.position for r in records]).astype(np.float32)
    velocity = np.stack([r.velocity for r in records]).astype(np.float32)
    yaw = np.array([r.yaw for r in records], dtype=np.float32)
    actions = np.stack([r.actions for r in records]).astype(np.float32)
    r = reward(position, goal[:, :3], yaw, yaw_of(goal[:, 3:7]), velocity, actions, yaw_enabled)
    raw = {k: np.stack(v) for k, v in loop.streams.raw.items() if v}
    return Episode(
        name=name,
        config=loop.config.config,
        seed=seed,
        t_s=np.array([rec.t_s for rec in records]) - records[0].t_s,
        obs=np.stack([rec.obs for rec in records]).astype(np.float32),
        obs_slices=dict(loop.streams.pre.slices),
        actions=actions,
        goal=goal,
        position=position,
        velocity=velocity,
        yaw=yaw,
        reward=r,
        yaw_enabled=yaw_enabled,
        raw=raw,
        meta={
            "code_version": code_version(),
            "stale_steps": int(sum(bool(rec.stale) for rec in records)),
            "safe_mode_steps": int(sum(bool(rec.safe_mode) for rec in records)),
            "controller_fault": loop.controller_fault,
            "t0_s": float(records[0].t_s),
            **meta,
        },
    )
