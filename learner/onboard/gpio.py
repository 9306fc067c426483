"""The digital output lines the onboard code drives: on the drone, the 24 VL53L1X XSHUT pins.

The onboard code only needs `write(line, high)`. The harness's emulated lines (harness/i2c/gpio.py) satisfy
it, and so does a thin wrapper over a real GPIO library on the Raspberry Pi, for example with gpiozero:

    class PiLines:
        def __init__(self, pins): self._leds = [gpiozero.DigitalOutputDevice(p) for p in pins]
        def write(self, line, high): self._leds[line].value = high

Line numbers are the onboard code's own (0..n-1), not BCM pin numbers; the mapping lives in the wrapper.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class OutputLines(Protocol):
    """A set of digital outputs addressed 0..n-1."""

    def write(self, line: int, high: bool) -> None:
        """Drive `line` high (True) or low (False)."""
        ...
