"""The loop's controller slot: the protocol every controller follows, and the learnt controller's goal trim.

Light on purpose (no torch): the loop, the PID and the command line need these without loading a network.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path
from typing import Protocol

import numpy as np

from learner.onboard.control import ControlLimits
from learner.onboard.pid import ExplorationConfig, PidController
from learner.onboard.streams import Measured
from learner.onboard.tof_layout import TofLayout
from learner.onboard.tof_position import RoomConfig

__all__ = ["RELATIVE_POSITIONS", "STILL_MPS", "TRIM_SOURCES", "Controller", "Measured", "TrimConfig", "make_controller"]


class Controller(Protocol):
    """What the onboard loop calls once per 72 ms step."""

    def reset(self, goal: np.ndarray) -> None:
        """Start of an episode; goal (7,) = (x, y, z, qw, qx, qy, qz), cage frame."""

    def act(self, obs_step: np.ndarray, committed: np.ndarray, goal: np.ndarray, measured: Measured | None = None
            ) -> np.ndarray:  # fmt: skip
        """obs_step (D,): obs[t] as recorded; committed (2, 8, 4): (actions[t-1], actions[t]); goal (7,);
        measured: the newest mocap sample, which only the PID flies on (a learnt controller sees what its
        model observes). Returns actions[t+1], (8, 4) in [-1, 1], channels (roll, pitch, yaw, throttle)."""
        ...


TRIM_SOURCES = ("auto", "mocap", "tof", "readout", "off")
RELATIVE_POSITIONS = ("auto", "mocap", "readout")
# The speed gate per trim source. The LiDAR rows' policies wander about the goal faster than the Mocap rows', so
# the ToF fix's gate is wider, or their trim would hold through most of the hover (docs/experiments/goal-trim.md).
STILL_MPS = {"mocap": 0.1, "readout": 0.1, "tof": 0.2, "off": 0.0}


@dataclasses.dataclass(frozen=True)
class TrimConfig:
    """[loop.trim] (the onboard program's --trim-config file: [trim]): the learnt controller's goal trim (see
    the module's docstring)."""

    # "mocap" | "tof" | "readout" | "off"; "auto": the first of mocap, tof and readout the controller can use
    source: str = "auto"
    gain_per_s: float = 1.0  # trim per second per metre of offset: a time constant of about a second
    radius_m: float = 0.3  # integrates only this close to the goal, so the approach winds nothing up
    # And only this slow: a steady offset, not a swing that the integral would feed. None: STILL_MPS[source].
    still_mps: float | None = None
    limit_m: float = 0.2  # per axis
    room: RoomConfig = dataclasses.field(default_factory=RoomConfig)  # the walls that "tof" measures against
    # The position the relative goal is taken from: "mocap" (measured), "readout" (the filter's, as the policy
    # was trained); "auto": mocap where the configuration measures it. Independent of `source`.
    relative_position: str = "auto"

    def __post_init__(self) -> None:
        if self.source not in TRIM_SOURCES:
            raise ValueError(f"trim source={self.source!r}: one of {TRIM_SOURCES}")
        if self.relative_position not in RELATIVE_POSITIONS:
            raise ValueError(f"trim relative_position={self.relative_position!r}: one of {RELATIVE_POSITIONS}")
        still = () if self.still_mps is None else (self.still_mps,)
        if not all(v >= 0 for v in (self.gain_per_s, self.radius_m, *still, self.limit_m)):
            raise ValueError(f"trim gain_per_s, radius_m, still_mps and limit_m must be >= 0: {self}")


def make_controller(spec: str, limits: ControlLimits, seed: int, trim: TrimConfig | None = None,
                    tof_layout: TofLayout | None = None, sample: bool = False) -> Controller:  # fmt: skip
    """The controller for the loop's slot (learner.onboard.controller.Controller), from its spec:
    'pid' (fly to the goal), 'explore' (the PID chasing random targets), 'package.module:Class' (any class
    with the Controller methods, built without arguments) or the path of a learnt controller's checkpoint.
    `trim`: a learnt controller's goal trim (learner.onboard.controller.TrimConfig; by default its defaults), which for
    the LiDAR configurations measures the position from the ToF ranges where `tof_layout` gives the mounts."""
    if spec in ("pid", "explore"):
        exploration = ExplorationConfig() if spec == "explore" else None
        return PidController(limits=limits, explore=exploration, seed=seed)
    if ":" in spec and not Path(spec).exists():
        module, _, name = spec.partition(":")
        return getattr(importlib.import_module(module), name)()
    from learner.onboard.controller import load_controller  # torch, only for a learnt controller

    return load_controller(spec, sample=sample, seed=seed, trim=trim, tof_layout=tof_layout)
