"""The onboard loop's time. The loop asks `wait_until(t)` and reads `now()`; nothing else.

On the drone, WallClock sleeps. In the harness, a lockstep clock (harness/world.py) steps the simulated world
up to t instead, as fast as the CPU allows, so the same loop code runs unchanged in both places.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock started."""
        ...

    def wait_until(self, t: float) -> None:
        """Return once now() >= t (at once if it already is)."""
        ...


class WallClock:
    """Wall time, for the real drone and the harness's real-time mode."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)
