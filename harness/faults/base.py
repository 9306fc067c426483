"""What every fault family shares: the flight clock the fault windows are measured on, and seeded faults."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from harness.faults.spec import FaultSpec

SEED_SALT = 0xFA017  # keeps the faults' streams apart from the devices' own (the ToF ring seeds with [seed, i])


class FlightClock:
    """Seconds of flight: the world's time less `t0`, the controller's first step; -inf until it is set."""

    def __init__(self, now: Callable[[], float]) -> None:
        self._now = now
        self.t0: float | None = None

    def __call__(self) -> float:
        return -math.inf if self.t0 is None else self._now() - self.t0

    @property
    def world_s(self) -> float:
        return self._now()


@dataclass
class Fault:
    spec: FaultSpec
    rng: np.random.Generator

    def active(self, t_s: float) -> bool:
        return self.spec.active(t_s)


def seeded(specs: Sequence[FaultSpec], seed: int, kinds: set[str]) -> list[Fault]:
    """The specs of these kinds, each with its own stream: drawn from (seed, its place in the list)."""
    return [Fault(s, np.random.default_rng([seed, SEED_SALT, i])) for i, s in enumerate(specs) if s.kind in kinds]
