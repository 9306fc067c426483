"""The controller slot of the onboard 72 ms loop, and the learnt controller that fills it.

Timing at a step boundary t (the paper's control-loop timing figure, in the recorder's indexing): the loop has
just assembled obs[t] from the window (t-1, t]; actions[t-1] has been flown, actions[t] is being flown now and
was chosen one interval ago. Both are "committed". The controller returns actions[t+1], which the loop flies
in (t+1, t+2]. Which of the committed actions the model treats as driving z_t -> z_{t+1} is the training
config's `action_delay` (see learner.model.inputs), stored in the checkpoint.

The learnt controller loads only what the drone needs (the paper's appendix "Onboard Computational Cost"):
the filter (q_meas, the z and s transitions, the initial-state encoder) and the policy; no decoder, reward or
value network. Its first state comes from the encoder over the first `init_window` steps, followed by
filter steps over that window; until the window is full it returns zeros (level attitude, throttle 0, which
Betaflight's angle mode roughly holds in a hover). It runs on the CPU with state means, and with the policy's
mean action unless `sample` is set (then seeded, so a run is reproducible).

The goal trim (TrimConfig) is integral action around the policy, and not the paper's: the policy is a
static map from state and goal to action, so where its model is a little wrong it settles a little off the
goal, with no state to integrate that away. Near the goal, while the drone hovers nearly still, the trim
integrates the offset between a position and the goal, and moves the goal the policy is given against it. The
position is measured where the configuration can: the mocap position, or for the LiDAR rows the one that the
ToF ranges fix in the room's walls (learner.onboard.tof_position); else the filter's readout. It holds while
the position is missing or frozen. `source = "off"` flies the policy alone, as the paper did
(docs/experiments/goal-trim.md).

The relative goal (a model with vld `relative_goal`): the policy sees the goal minus the drone's position,
and its velocity, in its heading frame. Imagination trains it on the readout's position, which is there the
truth; in flight the readout is an estimate, worst in the Mocap configurations, which observe no velocity.
Where the configuration measures the position, the relative goal takes it from the mocap
(`relative_position`), and the velocity and heading still from the readout
(docs/experiments/relative-position.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from learner.model.agent import Policy
from learner.model.checkpoint import load_parts
from learner.model.inputs import ACT_DIM, CHANNELS, DataConfig, goal_features, obs_columns
from learner.model.vld import OBS_CLIP, VAR_CEIL, VAR_FLOOR, Filter, bounded_var, fuse
from learner.onboard.preprocess import mocap_position
from learner.onboard.slot import STILL_MPS, Measured, TrimConfig
from learner.onboard.tof_layout import TofLayout
from learner.onboard.tof_position import TofLocator, observed
from learner.timing import STEP_S, SUB_ACTIONS


class LearntController:
    """Filter plus policy, one step per call (the `Controller` protocol)."""

    def __init__(
        self,
        filt: Filter,
        policy: Policy,
        data: DataConfig,
        obs_slices: dict[str, tuple[int, int]],
        sample: bool = False,
        seed: int = 0,
        readout: torch.nn.Module | None = None,
        trim: TrimConfig | None = None,
        tof_layout: TofLayout | None = None,
    ):
        self.filter, self.policy = filt.eval(), policy.eval()
        self.readout = readout.eval() if readout is not None else None
        self.data, self.sample, self.seed = data, sample, seed
        self.obs_slices = obs_slices
        trim = trim or TrimConfig()
        source = trim.source
        has_tof = (
            tof_layout is not None
            and {"lidar", "imu_attitude", "compass"} <= set(obs_slices)
            and obs_slices["lidar"][1] - obs_slices["lidar"][0] == len(tof_layout.sensors)
        )
        unusable = {  # each source, and why this controller cannot use it
            "mocap": "" if "mocap_pose" in data.streams else f"its configuration sees no mocap ({data.streams})",
            "tof": "" if has_tof else "it needs the LiDAR, attitude and compass, and the drone's ToF layout for them",
            "readout": "" if readout is not None else "it has no readout (its model has no relative_goal)",
            "off": "",
        }
        if source == "auto":
            source = next(s for s, why in unusable.items() if not why)
        if unusable[source]:
            raise ValueError(f"trim source {source!r}: {unusable[source]}")
        self.trim_cfg, self.trim_source = trim, source
        self.still_mps = STILL_MPS[source] if trim.still_mps is None else trim.still_mps
        relative = trim.relative_position
        if relative == "auto":
            relative = "mocap" if readout is not None and not unusable["mocap"] else "readout"
        elif relative == "mocap" and (readout is None or unusable["mocap"]):
            why = "it has no relative goal (its model has no relative_goal)" if readout is None else unusable["mocap"]
            raise ValueError(f"relative_position {relative!r}: {why}")
        self.relative_position = relative
        self.locator = TofLocator(tof_layout, trim.room) if source == "tof" else None
        self.columns = obs_columns(obs_slices, data.streams, data.imu_yaw)
        self.obs_width = max(stop for _, stop in obs_slices.values())
        self.nets = OnboardNets(self.filter, self.readout)
        self._goal_in: np.ndarray | None = None  # goal_features of the last trimmed goal, kept while it holds
        self._goal_out: Tensor | None = None
        self.reset(np.array([0, 0, 1, 1, 0, 0, 0], np.float32))

    def reset(self, goal: np.ndarray) -> None:
        self.generator = torch.Generator().manual_seed(self.seed)
        self.window_obs: list[np.ndarray] = []
        self.window_acts: list[np.ndarray] = []  # actions[-1], actions[0], ...: window_acts[k] = actions[k-1]
        self.z: torch.Tensor | None = None
        self.s: torch.Tensor | None = None
        self.older: np.ndarray | None = None  # committed[0] of the previous call: actions[t-2]
        self.trim, self.trim_goal = np.zeros(3), np.asarray(goal, np.float64).copy()
        self.last_position = np.full(3, np.nan)  # the trim's position one step ago
        self.last_measured: np.ndarray | None = None  # and the mocap or ToF columns it came from

    @torch.no_grad()
    def act(self, obs_step: np.ndarray, committed: np.ndarray, goal: np.ndarray, measured: Measured | None = None
            ) -> np.ndarray:  # fmt: skip
        obs_step, committed, goal = np.asarray(obs_step), np.asarray(committed), np.asarray(goal)
        if committed.shape != (2, SUB_ACTIONS, len(CHANNELS)) or goal.shape != (7,):
            raise ValueError(f"committed {committed.shape} must be (2, 8, 4) and goal {goal.shape} (7,)")
        # Columns the preprocessor added after the recording (at the end) are not the model's to read.
        if obs_step.ndim != 1 or obs_step.shape[0] < self.obs_width:
            raise ValueError(f"obs_step has shape {obs_step.shape}, expected at least ({self.obs_width},) as recorded")
        committed = np.clip(_finite(committed), -1.0, 1.0).astype(np.float32)
        x = torch.from_numpy(_finite(obs_step[self.columns]).astype(np.float32))[None]
        delay = self.data.action_delay
        if self.z is None:
            if not self.window_acts:
                self.window_acts.append(committed[0].reshape(ACT_DIM))
            self.window_acts.append(committed[1].reshape(ACT_DIM))
            self.window_obs.append(x[0])
            self.older = committed[0]
            if len(self.window_obs) < self.filter.cfg.init_window:
                return np.zeros((SUB_ACTIONS, len(CHANNELS)), np.float32)
            self._initialise()
        else:
            u = committed[0] if delay == 0 else self.older
            self.z, self.s = self.nets.filter_step(self.z, self.s, torch.from_numpy(u.reshape(1, ACT_DIM)), x)
            self.older = committed[0]
        feat = self.nets.readout(self.z) if self.readout is not None else None
        goal = self._trimmed(goal, obs_step, feat)
        g = self._goal_features(goal.astype(np.float32))
        if feat is not None:
            rel = relative_goal_one(
                self._measured(feat, obs_step), g, self.data.goal_scale, self.filter.cfg.relative_yaw
            )
            g = torch.cat([g, rel], -1)
        out = self.policy(
            torch.cat([self.z, self.s], -1),
            torch.from_numpy(committed)[None],
            g,
            generator=self.generator,
            deterministic=not self.sample,
        )
        return out[0].clamp(-1.0, 1.0).numpy()

    def _goal_features(self, goal: np.ndarray) -> Tensor:
        """goal_features of the (trimmed) goal as a (1, G) tensor; the same goal as the last step's gives the
        last step's tensor (it is never written to)."""
        if self._goal_in is None or not np.array_equal(goal, self._goal_in):
            self._goal_in = goal.copy()
            self._goal_out = torch.from_numpy(goal_features(goal, self.data.goal_scale))[None]
        return self._goal_out

    def _measured(self, feat: torch.Tensor, obs_step: np.ndarray) -> torch.Tensor:
        """The readout's features with the mocap position in place of the read-out one (relative_position
        "mocap"), while the mocap delivers; through a dropout, the readout's."""
        if self.relative_position != "mocap":
            return feat
        position = mocap_position(obs_step[slice(*self.obs_slices["mocap_pose"])])
        if not np.all(np.isfinite(position)):
            return feat
        out = feat.clone()
        out[0, :3] = torch.from_numpy(position.astype(np.float32))
        return out

    def _trimmed(self, goal: np.ndarray, obs_step: np.ndarray, feat: torch.Tensor | None) -> np.ndarray:
        """The goal moved against the integrated offset; a new goal starts a new trim."""
        if self.trim_source == "off":
            return goal
        if not np.array_equal(goal, self.trim_goal):
            self.trim, self.trim_goal = np.zeros(3), goal.astype(np.float64)
        frozen = False
        if self.trim_source == "readout":
            position = feat[0, :3].numpy().astype(np.float64)
        else:
            measured = obs_step[slice(*self.obs_slices["mocap_pose" if self.trim_source == "mocap" else "lidar"])]
            # A tracker or a ToF ring that repeats its readings to the bit has frozen (a real one's noise, a few
            # tenths of a millimetre, never does): its position would read as a drone hovering perfectly still.
            frozen = self.last_measured is not None and np.array_equal(measured, self.last_measured)
            self.last_measured = measured.copy()
            position = mocap_position(measured) if self.trim_source == "mocap" else self._tof_position(obs_step, feat)
        offset, speed = position - goal[:3], np.linalg.norm(position - self.last_position) / STEP_S
        self.last_position = position
        cfg = self.trim_cfg
        # NaN (a mocap dropout, or the step after one) compares false: the trim holds, as it does while frozen.
        if not frozen and np.linalg.norm(offset) <= cfg.radius_m and speed <= self.still_mps:
            self.trim = np.clip(self.trim + cfg.gain_per_s * STEP_S * offset, -cfg.limit_m, cfg.limit_m)
        return np.concatenate([goal[:3] - self.trim, goal[3:]])

    def _tof_position(self, obs_step: np.ndarray, feat: torch.Tensor | None) -> np.ndarray:
        """The position the ToF ranges fix, from the last one (or the readout, or the room's centre)."""
        start = self.last_position
        if not np.all(np.isfinite(start)):
            room = self.trim_cfg.room
            start = feat[0, :3].numpy() if feat is not None else (np.add(room.low_m, room.high_m) / 2)
        return self.locator.locate(*observed(obs_step, self.obs_slices), start)

    def _initialise(self) -> None:
        """Initial state from the window, then filter steps through it (the paper's onboard start)."""
        delay, w = self.data.action_delay, self.filter.cfg.init_window
        x = torch.stack(self.window_obs)[None]  # (1, W, D)
        u = torch.from_numpy(np.stack(self.window_acts[1 - delay : 1 - delay + w]))[None]  # u_k = actions[k-delay]
        self.z, self.s = self.filter.filter_window(x, u)
        self.window_obs, self.window_acts = [], []


_einsum = torch._VF.einsum


def relative_goal_one(feat: Tensor, goal: Tensor, goal_scale: float, yaw: bool) -> Tensor:
    """`relative_goal` of one state (1, 8) and goal (1, G): the same float32 operations in the same order, on
    numpy scalars, where each of the torch version's 30 operations on one-element tensors costs microseconds
    (the same results to the bit: tests/test_speed_equivalence.py)."""
    f, g = feat[0].numpy(), goal[0].numpy()
    c, s = f[6], f[7]
    # torch's float32 sqrt is not numpy's to the last bit: the one operation left to torch
    norm = np.maximum(torch.sqrt(torch.from_numpy(np.array([c * c + s * s], np.float32))).numpy()[0], np.float32(1e-6))
    c, s = c / norm, s / norm
    scale = np.float32(goal_scale)
    d0, d1, d2 = g[0] * scale - f[0], g[1] * scale - f[1], g[2] * scale - f[2]
    v0, v1, v2 = f[3], f[4], f[5]
    parts = [c * d0 + s * d1, -s * d0 + c * d1, d2, c * v0 + s * v1, -s * v0 + c * v1, v2]
    if yaw:
        gc, gs = g[3], g[4]
        parts += [gc * c + gs * s, gs * c - gc * s]
    return torch.from_numpy(np.array(parts, np.float32))[None]


def _finite(a: np.ndarray) -> np.ndarray:
    """np.nan_to_num(a), skipped where every entry is finite (a copy or a view: the caller only reads it)."""
    return a if np.isfinite(a).all() else np.nan_to_num(a)


def _layers(net: nn.Sequential) -> list:
    """A Sequential of Linear and activation modules as (weight, bias) pairs and activation functions."""
    acts = {nn.ReLU: torch.relu, nn.Tanh: torch.tanh}
    out = []
    for layer in net:
        if isinstance(layer, nn.Linear):
            out.append((layer.weight, layer.bias))
        elif type(layer) in acts:
            out.append(acts[type(layer)])
        else:
            raise TypeError(f"onboard network layer {layer!r}: expected Linear, ReLU or Tanh")
    return out


def _forward(layers: list, x: Tensor) -> Tensor:
    for layer in layers:
        x = F.linear(x, *layer) if isinstance(layer, tuple) else layer(x)
    return x


class OnboardNets:
    """The filter's batch-1, mean-only step and the readout as plain functions of the modules' weights: the same
    torch operations in the same order as `Filter.filter_step(..., mean_only=True)`, `Filter.measure` and the
    readout (so the same outputs to the bit), without nn.Module's per-call machinery, which is most of a batch-1
    step's time. The weights are the modules' own tensors, frozen in eval; softplus(C) is computed once. (The
    policy's networks go through `vld.sequential`, the same saving.)"""

    def __init__(self, filt: Filter, readout: nn.Module | None):
        self.cfg, self.nz = filt.cfg, filt.cfg.z_dim
        self.meas, self.meas_shift = _layers(filt.meas.net), filt.meas.var_shift
        self.s_trans, self.s_shift = _layers(filt.s_trans.net), filt.s_trans.var_shift
        self.alpha_w, self.alpha_b = filt.alpha.weight, filt.alpha.bias
        self.A, self.B = filt.A, filt.B
        with torch.no_grad():
            self.c = F.softplus(filt.C)
        self.readout_layers = _layers(readout) if readout is not None else None

    def filter_step(self, z: Tensor, s: Tensor, u: Tensor, x: Tensor) -> tuple[Tensor, Tensor]:
        """(z_t, s_t) means from (z_{t-1}, s_{t-1}), u_{t-1} (1, U) and x_t (1, D)."""
        nz = self.nz
        mean, raw = _forward(self.meas, x.clamp(-OBS_CLIP, OBS_CLIP)).chunk(2, dim=-1)
        var = bounded_var(raw + self.meas_shift)
        mz, vz, ms, vs = mean[..., :nz], var[..., :nz], mean[..., nz:], var[..., nz:]
        s_mean, raw = _forward(self.s_trans, torch.cat([s, z, u], dim=-1)).chunk(2, dim=-1)
        s_next = fuse(s_mean, bounded_var(raw + self.s_shift), ms, vs)[0]
        alpha = torch.sigmoid(F.linear(s_next, self.alpha_w, self.alpha_b))
        # torch.einsum's own call for two operands, without its Python wrapper (torch.functional.einsum)
        az = _einsum("bm,bmi->bi", (alpha, _einsum("mij,bj->bmi", (self.A, z))))
        bu = _einsum("bm,bmi->bi", (alpha, _einsum("mij,bj->bmi", (self.B, u))))
        z_var = (alpha @ self.c + VAR_FLOOR).clamp(max=VAR_CEIL)
        z_mean = z + az + bu if self.cfg.residual else az + bu
        return fuse(z_mean, z_var, mz, vz)[0], s_next

    def readout(self, z: Tensor) -> Tensor:
        return _forward(self.readout_layers, z)


def load_controller(path: str | Path, sample: bool = False, seed: int = 0, trim: TrimConfig | None = None,
                    tof_layout: TofLayout | None = None) -> LearntController:  # fmt: skip
    """The onboard controller from a checkpoint written by `flyhil train` (controller.pt); `tof_layout`, the
    drone's ToF mounts, lets the LiDAR configurations' goal trim measure its position."""
    parts = load_parts(path)
    return LearntController(parts.filter, parts.policy, parts.data, parts.obs_slices, sample, seed, parts.readout,
                            trim, tof_layout)  # fmt: skip
