"""The PID exploration controller of the paper's "Data Collection": a cascaded position, velocity and attitude
controller that flies to random targets, each target component redrawn after its own random interval.

Only the outer loops live here: position -> velocity -> tilt and throttle, and yaw -> yaw rate. The
attitude loop is Betaflight's angle mode on the flight controller. The output is the same as any
controller's: the next interval's 8 sub-actions, normalised to [-1, 1] (learner/onboard/control.py says what they mean).
It needs position, velocity and yaw, which in the cage come from the motion capture in every drone
configuration: the paper collected its first data this way for all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from learner.onboard.control import ANGLE_LIMIT_DEG, ControlLimits
from learner.onboard.preprocess import yaw_of
from learner.onboard.streams import Measured
from learner.timing import STEP_S

G = 9.80665


@dataclass(frozen=True)
class PidGains:
    """[pid] table."""

    position_p: float = 1.2  # 1/s: position error -> velocity set point
    max_speed_mps: float = 0.8
    max_climb_mps: float = 0.5
    velocity_p: float = 2.5  # 1/s: velocity error -> horizontal acceleration
    velocity_i: float = 0.3
    max_tilt_deg: float = 18.0
    climb_p: float = 3.0  # 1/s: vertical velocity error -> vertical acceleration
    climb_i: float = 1.5  # integrates the hover-throttle error (battery sag, mass)
    throttle_per_mps2: float = 0.13  # normalised throttle per m/s^2: centre stick hovers, about 7.5 m/s^2 per unit
    yaw_p: float = 1.5  # 1/s: yaw error -> yaw rate
    max_yaw_rate_dps: float = 60.0


@dataclass(frozen=True)
class ExplorationConfig:
    """[exploration] table: where and how often the random targets move."""

    x_m: tuple[float, float] = (-1.0, 1.0)
    y_m: tuple[float, float] = (-1.0, 1.0)
    z_m: tuple[float, float] = (0.4, 1.5)  # the scenarios hover up to 1.3 m (over a marker on a 0.3 m box)
    mean_interval_s: float = 1.0  # each component redrawn after an exponential interval of this mean
    min_interval_s: float = 0.3
    # Faster than the PID flies to a goal: the model must have seen the speeds a learnt policy reaches, and
    # how the drone brakes from them. Trained on flights capped at 0.8 and 0.5 m/s, it had the drone stop
    # a fast climb twice as quickly as the sim does, and its policy overshot into the ceiling.
    max_speed_mps: float = 1.5
    max_climb_mps: float = 1.0


@dataclass
class Target:
    position: np.ndarray  # cage frame, m
    yaw: float  # rad


class CascadedPid:
    """Position, velocity and yaw loops around Betaflight's angle mode."""

    def __init__(self, gains: PidGains | None = None, limits: ControlLimits | None = None, dt: float = STEP_S):
        self.gains = gains or PidGains()
        self.limits = limits or ControlLimits()
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self._vel_integral = np.zeros(3)

    def __call__(self, position: np.ndarray, velocity: np.ndarray, yaw: float, target: Target) -> np.ndarray:
        """One normalised sub-action (roll, pitch, yaw, throttle) for the current state."""
        g = self.gains
        v_set = g.position_p * (target.position - position)
        horizontal = np.linalg.norm(v_set[:2])
        if horizontal > g.max_speed_mps:
            v_set[:2] *= g.max_speed_mps / horizontal
        v_set[2] = np.clip(v_set[2], -g.max_climb_mps, g.max_climb_mps)
        err = v_set - velocity
        self._vel_integral = np.clip(self._vel_integral + err * self.dt, -2.0, 2.0)
        acc = np.empty(3)
        acc[:2] = g.velocity_p * err[:2] + g.velocity_i * self._vel_integral[:2]
        acc[2] = g.climb_p * err[2] + g.climb_i * self._vel_integral[2]
        # Horizontal acceleration in the heading frame: forward needs nose down (+pitch), left needs a left
        # roll (-roll in Betaflight's convention, right wing down positive).
        c, s = math.cos(yaw), math.sin(yaw)
        fwd, left = c * acc[0] + s * acc[1], -s * acc[0] + c * acc[1]
        max_tilt = math.radians(g.max_tilt_deg)
        pitch = float(np.clip(math.atan2(fwd, G), -max_tilt, max_tilt))
        roll = float(np.clip(-math.atan2(left, G), -max_tilt, max_tilt))
        yaw_err = (target.yaw - yaw + math.pi) % (2 * math.pi) - math.pi
        yaw_rate = np.clip(g.yaw_p * math.degrees(yaw_err), -g.max_yaw_rate_dps, g.max_yaw_rate_dps)
        lim = self.limits
        action = np.array(
            [
                math.degrees(roll) / ANGLE_LIMIT_DEG / lim.roll,
                math.degrees(pitch) / ANGLE_LIMIT_DEG / lim.pitch,
                # A positive yaw stick turns the nose right, which lowers the cage-frame yaw; Betaflight's
                # centre slope is 200 deg/s per unit deflection.
                -yaw_rate / 200.0 / lim.yaw,
                g.throttle_per_mps2 * acc[2],
            ]
        )
        return np.clip(action, -1.0, 1.0)


@dataclass
class RandomTargets:
    """Each of x, y, z and yaw redrawn independently after its own random interval (the paper's scheme)."""

    config: ExplorationConfig
    rng: np.random.Generator
    target: Target = field(init=False)

    def __post_init__(self) -> None:
        c = self.config
        self._ranges = [c.x_m, c.y_m, c.z_m, (-math.pi, math.pi)]
        values = [self.rng.uniform(lo, hi) for lo, hi in self._ranges]
        self.target = Target(np.array(values[:3]), values[3])
        self._next = np.array([self._interval() for _ in range(4)])

    def _interval(self) -> float:
        return max(self.config.min_interval_s, self.rng.exponential(self.config.mean_interval_s))

    def update(self, t: float) -> Target:
        for i in range(4):
            if t >= self._next[i]:
                value = self.rng.uniform(*self._ranges[i])
                if i < 3:
                    self.target.position[i] = value
                else:
                    self.target.yaw = value
                self._next[i] = t + self._interval()
        return self.target


class PidController:
    """The controller-slot face of the cascaded PID (learner.onboard.controller.Controller).

    It flies on the newest mocap sample the loop hands it (`measured`) rather than on obs[t], so it flies in
    every drone configuration, as the paper's data collection did. With `explore` it chases
    RandomTargets; otherwise it flies to the goal (the pose to hover at: position and yaw). Because what it
    chooses now is flown one interval later, it aims from the state predicted `lead_s` ahead.
    """

    def __init__(
        self,
        gains: PidGains | None = None,
        limits: ControlLimits | None = None,
        explore: ExplorationConfig | None = None,
        seed: int = 0,
        lead_s: float = 0.108,
    ) -> None:
        if explore is not None:
            gains = replace(
                gains or PidGains(), max_speed_mps=explore.max_speed_mps, max_climb_mps=explore.max_climb_mps
            )
        self.pid = CascadedPid(gains, limits)
        self.explore = explore
        self.seed = seed
        self.lead_s = lead_s
        self.targets: RandomTargets | None = None
        self.landing_at: np.ndarray | None = None  # set by land(): descend straight down from here

    def reset(self, goal: np.ndarray) -> None:
        self.pid.reset()
        if self.explore is not None:
            self.targets = RandomTargets(self.explore, np.random.default_rng(self.seed))

    def land(self, measured: Measured | None) -> None:
        """From now on, descend where the drone is (its last mocap position) and hold the yaw."""
        if measured is not None:
            self.landing_at = measured.pose.copy()

    def target(self, t: float, goal: np.ndarray) -> Target:
        if self.landing_at is not None:
            return Target(np.array([*self.landing_at[:2], -0.5]), float(yaw_of(self.landing_at[3:7])))
        if self.targets is not None:
            return self.targets.update(t)
        g = np.asarray(goal, dtype=np.float64)
        return Target(g[:3].copy(), float(yaw_of(g[3:7])))

    def act(self, obs_step: np.ndarray, committed: np.ndarray, goal: np.ndarray, measured: Measured | None = None
            ) -> np.ndarray:  # fmt: skip
        if measured is None:
            return np.zeros((8, 4))
        p, v = measured.pose, measured.velocity
        action = self.pid(p[:3] + v * self.lead_s, v, float(yaw_of(p[3:7])), self.target(measured.t_s, goal))
        return np.tile(action, (8, 1))
