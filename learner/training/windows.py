"""Training data from recorded episodes: sliding windows, goal relabelling, held-out episodes, alignment check.

Alignment (the most common silent bug in this family of methods). In the recording, actions[t] is flown in
(t, t+1] and obs[t+1] is the first observation it affects. With `action_delay = 0` the model's control u_t,
which drives z_t -> z_{t+1}, is actions[t]; with `action_delay = 1` it is actions[t-1] (the paper's timing
figure, where z_2 = f(x_2, u_1, z_1) while u_2 and u_3 are still in flight). Either way the policy at step t
sees the two committed actions (actions[t-1], actions[t]) and chooses actions[t+1], and the reward at t is
r(z_t, actions[t], goal). `estimate_action_delay` checks the setting against the data.
"""

from __future__ import annotations

import numpy as np

from learner.model.inputs import ACT_DIM, DataConfig, goal_features, goal_yaw, obs_columns
from learner.model.reward import reward
from learner.onboard.episode import Episode


def select_obs(ep: Episode, streams: tuple[str, ...], imu_yaw: bool = True) -> np.ndarray:
    """The columns of the chosen streams, in the configured order: (T, D)."""
    return ep.obs[:, obs_columns(ep.obs_slices, streams, imu_yaw)].astype(np.float32)


def split_episodes(episodes: list[Episode], val_fraction: float, seed: int) -> tuple[list[Episode], list[Episode]]:
    """Hold whole episodes out: windows of one flight overlap heavily, so a window split would leak."""
    if len(episodes) < 2:
        raise ValueError(f"need at least 2 episodes to hold one out for validation, got {len(episodes)}")
    order = np.random.default_rng(seed).permutation(len(episodes))
    n_val = min(len(episodes) - 1, max(1, round(val_fraction * len(episodes))))
    val = sorted(order[:n_val].tolist())
    return [e for i, e in enumerate(episodes) if i not in val], [episodes[i] for i in val]


class Windows:
    """Sliding windows over episodes, with goal relabelling from the motion-capture truth."""

    def __init__(self, episodes: list[Episode], cfg: DataConfig):
        self.cfg = cfg
        self.episodes = [e for e in episodes if len(e) >= cfg.window + 1]
        if not self.episodes:
            raise ValueError(f"no episode is longer than the {cfg.window}-step window plus one")
        self.x = [select_obs(e, cfg.streams, cfg.imu_yaw) for e in self.episodes]
        self.acts = [e.actions.reshape(len(e), ACT_DIM) for e in self.episodes]
        # A window starts at t >= 1 so that actions[t-1] (committed, and u_t when action_delay = 1) exists.
        self.starts = [len(e) - cfg.window for e in self.episodes]

    def window(self, i: int, start: int, goal: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Episode i's window [start, start + window); `goal` (7,) relabels it."""
        ep, stop = self.episodes[i], start + self.cfg.window
        acts = self.acts[i][start - 1 : stop]  # actions[start-1 .. stop-1]
        if goal is None:
            goal_pose, r = ep.goal[start:stop], ep.reward[start:stop]
        else:
            goal_pose = np.broadcast_to(goal, (self.cfg.window, 7))
            r = reward(
                ep.position[start:stop], goal_pose[:, :3], ep.yaw[start:stop], goal_yaw(goal_pose),
                ep.velocity[start:stop], ep.actions[start:stop], ep.yaw_enabled,
            )  # fmt: skip
        return {
            "x": self.x[i][start:stop],
            "u": acts[1:] if self.cfg.action_delay == 0 else acts[:-1],
            "a": acts[1:],
            "prev": acts[:-1],
            "goal": goal_features(goal_pose, self.cfg.goal_scale),
            "r": (r * self.cfg.reward_scale).astype(np.float32),
            # What a reward for another goal is recomputed from: mocap truth and the goal's orientation.
            "truth": np.concatenate([ep.position[start:stop], ep.velocity[start:stop], ep.yaw[start:stop, None]], 1),
            "goal_quat": np.ascontiguousarray(goal_pose[:, 3:], dtype=np.float32),
        }

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        weights = np.asarray(self.starts, float) / sum(self.starts)
        out = []
        for i in rng.choice(len(self.episodes), size=batch, p=weights):
            start = int(rng.integers(1, self.starts[i] + 1))
            goal = None
            if rng.random() < self.cfg.relabel_prob:
                pos = rng.uniform(self.cfg.goal_low, self.cfg.goal_high)
                goal = np.concatenate([pos, self.episodes[i].goal[start, 3:]]).astype(np.float32)
            out.append(self.window(i, start, goal))
        return {k: np.stack([w[k] for w in out]) for k in out[0]}

    def all_windows(self) -> dict[str, np.ndarray]:
        """Non-overlapping windows with their recorded goals: a fixed validation batch."""
        out = [
            self.window(i, start)
            for i in range(len(self.episodes))
            for start in range(1, self.starts[i] + 1, self.cfg.window)
        ]
        return {k: np.stack([w[k] for w in out]) for k in out[0]}


def estimate_action_delay(episodes: list[Episode], streams: tuple[str, ...], max_shift: int = 2) -> dict[int, float]:
    """Relative residual of a least-squares fit obs[t+1] - obs[t] ~ (obs[t], obs[t-1], actions[t-d], 1) for each
    d in -max_shift..max_shift. The smallest is the delay the data supports. A negative one means an action
    "explains" an observation recorded before it was flown: the actions are logged late (or the observations
    early); one away from the configured `action_delay` means the recorder and the config disagree."""
    residuals = {}
    for d in range(-max_shift, max_shift + 1):
        rows, targets = [], []
        for ep in episodes:
            x, a = select_obs(ep, streams), ep.actions.reshape(len(ep), ACT_DIM)
            t = np.arange(max(1, max_shift), len(ep) - 1 - max_shift)  # the same steps for every d
            rows.append(np.concatenate([x[t], x[t - 1], a[t - d], np.ones((len(t), 1))], 1))
            targets.append(x[t + 1] - x[t])
        X, Y = np.concatenate(rows).astype(np.float64), np.concatenate(targets).astype(np.float64)
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        residuals[d] = float(np.sum((X @ coef - Y) ** 2) / max(np.sum((Y - Y.mean(0)) ** 2), 1e-12))
    return residuals
