"""What a learnt controller believed at each 72 ms step of a flight, read from its state just after it acted.

`BeliefProbe.after_step` is called once a step, after the onboard loop asked its controller for the next actions;
`track()`, after the flight, returns what harness/recording.py draws. The probe reads the learnt controller
(learner/onboard/controller.py) and changes nothing of it: during the flight it keeps copies of the filtered
state (z, s), the committed actions, the goal and the trim, and derives the trim's gate from the positions the
trim measured; after it, the read-out, the relative goal and the imagined futures are computed from those copies
in batches, with a torch generator of the probe's own. So a flight recorded flies bit for bit as one not
recorded, and costs little more (benchmarks/bench_recording.py).

Per step where the controller acted (not in its initial window, not bypassed by a safe mode):
  read-out      the readout's position, velocity and yaw of z
  goal seen     the goal less the trim (as `_trimmed` hands it to the policy), and the relative-goal features
                of the read-out (or, with relative_position "mocap", of the mocap position where it delivered)
  trim, gate    the trim, the position it measured (mocap, the ToF fix, the readout) and whether it integrated:
                near the goal (radius_m), slow (still_mps) and not frozen, as `_trimmed` decides
The imagined future, every `every` acted steps: the policy rolled out for its training horizon in the filter's
prior transitions as the controller phase imagines (learner/training/imagination.py: the readout's relative goal
at each imagined state, the control `action_delay` says drives each transition), from the filtered state and the
committed actions (actions[t-1], actions[t]) towards the goal seen: once with the noise's means and `samples`
times with the transition and policy noise. (In flight the relative goal may take the mocap's position; the
imagined one takes the readout's, as in training.)

A model without a readout (vld.reward_head = "mlp", no relative goal: the paper preset's models) has no map from
z to a pose in the controller checkpoint (its decoder stays in the training checkpoint), so there is no ghost and
no imagined trajectory in the cage: the track holds the size of z and s and the spread of the imagined fan's
final latent states, and `note` says so.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from learner.model.inputs import goal_features
from learner.model.vld import relative_goal
from learner.onboard.preprocess import mocap_position
from learner.timing import STEP_S

NO_READOUT_NOTE = (
    "This model has no readout (vld.reward_head = 'mlp', no relative goal): the controller checkpoint holds no map "
    "from the filtered state to a pose, so there is no ghost drone and no imagined trajectory in the cage. "
    "belief/latent/* shows the size of the filtered state (z, s) and belief/imagined/z_spread the spread of the "
    "imagined fan's final latent states."
)


@contextmanager
def one_thread() -> Iterator[None]:
    """torch on one thread, then as it was: small batches split over the cores of a loaded machine wait on them
    (a tiny layer then takes a millisecond instead of 30 us)."""
    n = torch.get_num_threads()
    if n != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if n != 1:
            torch.set_num_threads(n)


def learnt(controller) -> object | None:
    """The learnt controller in the loop's slot (under a fault wrapper, the one it wraps), or None."""
    inner = getattr(controller, "_controller", controller)
    return inner if all(hasattr(inner, a) for a in ("filter", "policy", "trim_source", "z")) else None


@dataclass
class BeliefTrack:
    """A flight's belief, over the n steps where the controller acted and the m steps it imagined from (cage frame).
    Fields that need a readout are None without one."""

    t: np.ndarray  # (n,) s of flight
    goal: np.ndarray  # (n, 7) the goal
    goal_seen: np.ndarray  # (n, 7) the goal the policy was handed, after the trim
    trim: np.ndarray  # (n, 3) m; the goal is moved by minus it
    trim_position: np.ndarray  # (n, 3) the position the trim measured; NaN where none (or the trim is off)
    gate: np.ndarray  # (n,) bool: the trim integrated
    z_norm: np.ndarray  # (n,)
    s_norm: np.ndarray  # (n,)
    t_fan: np.ndarray  # (m,)
    z_spread: np.ndarray  # (m,) mean std over the fan of its final latent states
    position: np.ndarray | None = None  # (n, 3) read-out
    velocity: np.ndarray | None = None  # (n, 3) m/s
    yaw: np.ndarray | None = None  # (n,) rad
    relative: np.ndarray | None = None  # (n, 6 or 8) the relative-goal features the policy saw (heading frame)
    imagined_mean: np.ndarray | None = None  # (m, H+1, 3) imagined read-out positions, the noise's means
    imagined: np.ndarray | None = None  # (m, samples, H+1, 3) with noise


class BeliefProbe:
    def __init__(self, controller, samples: int = 4, every: int = 7, seed: int = 0) -> None:
        self.c = controller
        self.samples, self.every, self.seed = samples, every, seed
        self.has_readout = controller.readout is not None
        self.note = "" if self.has_readout else NO_READOUT_NOTE
        self.horizon = int(controller.policy.cfg.horizon)
        self._position = np.full(3, np.nan)  # the trim's last_position and last_measured after the last step
        self._measured: np.ndarray | None = None
        self._rows: list[tuple] = []  # per acted step: t, z, s, goal, trim, trim position, gate, measured position
        self._fans: list[tuple] = []  # per imagining step: t, z, s, committed (2, 8, 4), trimmed goal (7,)

    def after_step(self, t: float, record) -> None:
        """Keep what the controller holds at `record`'s step (a learner.onboard.loop.StepRecord), `t` s in."""
        c = self.c
        before_position, before_measured = self._position, self._measured
        position, measured = getattr(c, "last_position", None), getattr(c, "last_measured", None)
        position = None if position is None else np.array(position, dtype=np.float64)
        measured = None if measured is None else np.array(measured)
        self._position, self._measured = position, measured
        if record.safe_mode or c.z is None:
            return
        goal = np.asarray(record.goal, np.float64)
        trim = np.array(c.trim, np.float64) if c.trim_source != "off" else np.zeros(3)
        trim_position, gate = np.full(3, np.nan), False
        if c.trim_source != "off" and position is not None:
            # The gate as _trimmed decides it: near the goal, slow and not frozen (NaN compares false).
            trim_position = position
            speed = np.linalg.norm(position - before_position) / STEP_S if before_position is not None else np.nan
            frozen = (c.trim_source in ("mocap", "tof") and before_measured is not None and measured is not None
                      and np.array_equal(measured, before_measured))  # fmt: skip
            near = np.linalg.norm(position - goal[:3]) <= c.trim_cfg.radius_m
            gate = bool(not frozen and near and speed <= c.still_mps)
        mocap = np.full(3, np.nan)
        if getattr(c, "relative_position", "readout") == "mocap":
            mocap = mocap_position(np.asarray(record.obs)[slice(*c.obs_slices["mocap_pose"])])
        self._rows.append((t, c.z.clone(), c.s.clone(), goal, trim, trim_position, gate, mocap))
        if (len(self._rows) - 1) % self.every == 0:
            older = getattr(c, "older", None)
            flying = np.clip(np.nan_to_num(np.asarray(record.actions)), -1.0, 1.0)
            a_prev = np.zeros_like(flying) if older is None else np.asarray(older)
            seen = np.concatenate([goal[:3] - trim, goal[3:]])
            self._fans.append((t, c.z.clone(), c.s.clone(), np.stack([a_prev, flying]).astype(np.float32), seen))

    def track(self) -> BeliefTrack | None:
        """The flight's belief, computed from the copies in batches; None if the controller never acted."""
        if not self._rows:
            return None
        with torch.no_grad(), one_thread():
            return self._track()

    def _track(self) -> BeliefTrack:
        c, data = self.c, self.c.data
        t, z, s, goal, trim, trim_position, gate, mocap = zip(*self._rows, strict=True)
        z, s = torch.cat(z), torch.cat(s)
        goal, trim = np.stack(goal), np.stack(trim)
        seen = np.concatenate([goal[:, :3] - trim, goal[:, 3:]], 1)
        out = BeliefTrack(np.array(t), goal, seen, trim, np.stack(trim_position), np.array(gate),
                          z.norm(dim=-1).numpy(), s.norm(dim=-1).numpy(), np.empty(0), np.empty(0))  # fmt: skip
        if self.has_readout:
            feat = c.readout(z)
            f = feat.numpy().astype(np.float64)
            out.position, out.velocity, out.yaw = f[:, :3], f[:, 3:6], np.arctan2(f[:, 7], f[:, 6])
            mocap = torch.from_numpy(np.stack(mocap).astype(np.float32))
            measured = feat.clone()  # the controller's _measured: the mocap position where it delivered
            ok = torch.isfinite(mocap).all(-1)
            measured[ok, :3] = mocap[ok]
            g = torch.from_numpy(goal_features(seen.astype(np.float32), data.goal_scale))
            out.relative = relative_goal(measured, g, data.goal_scale, c.filter.cfg.relative_yaw).numpy()
        if self._fans:
            self._imagine(out)
        return out

    def _imagine(self, out: BeliefTrack) -> None:
        """Every imagining step's fan, in one batch: row 0 of each the noise's means, then the samples."""
        c, k = self.c, self.samples + 1
        flt, policy, delay = c.filter, c.policy, c.data.action_delay
        t, z, s, committed, seen = zip(*self._fans, strict=True)
        m = len(t)
        z, s = torch.cat(z).repeat_interleave(k, 0), torch.cat(s).repeat_interleave(k, 0)
        committed = torch.from_numpy(np.stack(committed)).repeat_interleave(k, 0)
        g = torch.from_numpy(goal_features(np.stack(seen).astype(np.float32), c.data.goal_scale))
        g = g.repeat_interleave(k, 0)
        noise = torch.ones(m, k, 1)
        noise[:, 0] = 0.0
        noise = noise.reshape(m * k, 1)
        generator = torch.Generator().manual_seed(self.seed)

        def randn(like: torch.Tensor) -> torch.Tensor:
            return torch.randn(like.shape, generator=generator) * noise

        positions = []
        for _ in range(self.horizon):
            if self.has_readout:
                feat = c.readout(z)
                positions.append(feat[:, :3])
                goal_in = torch.cat([g, relative_goal(feat, g, c.data.goal_scale, flt.cfg.relative_yaw)], -1)
            else:
                goal_in = g
            mean, std = policy.distribution(torch.cat([z, s], -1), committed, goal_in)
            a_next = policy.squash(mean + std * randn(mean))
            u = committed[:, 1 - delay].flatten(1)
            s_mean, s_var = flt.s_prior(z, s, u)
            s = s_mean + s_var.sqrt() * randn(s_mean)
            z_mean, z_var = flt.z_trans(z, s, u)
            z = z_mean + z_var.sqrt() * randn(z_mean)
            committed = torch.stack([committed[:, 1], a_next], 1)
        out.t_fan = np.array(t)
        final = z.reshape(m, k, -1)[:, 1:]
        out.z_spread = final.std(1).mean(-1).numpy() if k > 2 else np.full(m, np.nan)
        if self.has_readout:
            positions.append(c.readout(z)[:, :3])
            fan = torch.stack(positions, 1).reshape(m, k, self.horizon + 1, 3).numpy().astype(np.float64)
            out.imagined_mean, out.imagined = fan[:, 0], fan[:, 1:]
