"""Timing faults of the onboard loop: a late 72 ms cycle. (Timestamp jitter is the mocap's: see mocap.py.)

`FaultyController` wraps the controller the loop asks at each step boundary. In lockstep the controller's
own computation takes no simulated time; a late cycle makes it take `severity` seconds (with probability
`probability` per cycle), so the world moves on while the loop waits for its answer, as a slow MPC or a
stalled Pi would. The loop then finds its next 9 ms ticks already past and sends them at once, as the real
loop does with its absolute tick times.

The wrapper also starts the flight clock: the loop resets its controller just before its first step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from harness.faults.base import FlightClock, seeded
from harness.faults.spec import FaultSpec

KINDS = {"loop_overrun"}


class FaultyController:
    def __init__(self, controller: Any, clock: FlightClock, run_until: Callable[[float], None],
                 specs: Sequence[FaultSpec], seed: int) -> None:  # fmt: skip
        self._controller = controller
        self._clock = clock
        self._run_until = run_until
        self._faults = seeded(specs, seed, KINDS)

    def reset(self, goal: np.ndarray) -> None:
        if self._clock.t0 is None:
            self._clock.t0 = self._clock.world_s
        self._controller.reset(goal)

    def act(self, obs: np.ndarray, actions: np.ndarray, goal: np.ndarray, measured: Any = None) -> np.ndarray:
        t = self._clock()
        late = sum(f.spec.severity for f in self._faults
                   if f.active(t) and f.rng.random() < f.spec.param("probability"))  # fmt: skip
        if late > 0:
            self._run_until(self._clock.world_s + late)
        return self._controller.act(obs, actions, goal, measured)

    def __getattr__(self, name: str):  # a learnt controller's extras (its model, its planner) stay reachable
        return getattr(self._controller, name)
