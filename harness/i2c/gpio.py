"""Emulated GPIO output lines (the XSHUT pins), satisfying learner.onboard.gpio.OutputLines.

A line change reaches its listeners (the devices wired to it) stamped with the bus clock, so a sensor
boots on the same clock that times its I2C traffic.
"""

from __future__ import annotations

from collections.abc import Callable

from harness.i2c.bus import I2CBus


class EmulatedLines:
    """`count` output lines, each starting at `initial` (a pull-up on the breakout board reads high)."""

    def __init__(self, bus: I2CBus, count: int, initial: bool = True) -> None:
        self._bus = bus
        self._levels = [initial] * count
        self._listeners: list[list[Callable[[bool, float], None]]] = [[] for _ in range(count)]

    def connect(self, line: int, listener: Callable[[bool, float], None]) -> None:
        """Wire `listener(high, t_s)` to `line`; it is told the line's current level at once."""
        self._listeners[line].append(listener)
        listener(self._levels[line], self._bus.now_s)
        self._bus.reschedule()

    def write(self, line: int, high: bool) -> None:
        if not 0 <= line < len(self._levels):
            raise ValueError(f"GPIO line {line} does not exist (0..{len(self._levels) - 1})")
        high = bool(high)
        if high == self._levels[line]:
            return
        self._levels[line] = high
        t = self._bus.now_s
        for listener in self._listeners[line]:
            listener(high, t)
        self._bus.reschedule()

    def read(self, line: int) -> bool:
        return self._levels[line]
