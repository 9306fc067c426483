"""Serial-link faults, on the onboard side of the FC's UART: lost bytes, corrupted bytes, a silent link.

`FaultyLink` wraps the byte link the onboard stack is handed (`write`/`read`), so the FC emulation and its
pipe stay as they are. Both directions suffer: bytes to the FC are dropped or changed before they go on the
wire, bytes from it after they arrive. A silent link passes nothing either way, and Betaflight's MSP
failsafe acts as it does without faults (signal lost after 200 ms, fail values, disarm).
"""

from __future__ import annotations

from collections.abc import Sequence

from harness.faults.base import FlightClock, seeded
from harness.faults.spec import FaultSpec
from learner.onboard.drivers.msp_client import SerialLink

KINDS = {"serial_loss", "serial_corrupt", "serial_silent"}


class FaultyLink:
    def __init__(self, link: SerialLink, clock: FlightClock, specs: Sequence[FaultSpec], seed: int) -> None:
        self._link = link
        self._clock = clock
        self._faults = seeded(specs, seed, KINDS)

    def _mangle(self, data: bytes) -> bytes:
        if not data:
            return data
        t = self._clock()
        active = [f for f in self._faults if f.active(t)]
        for f in active:
            if f.spec.kind == "serial_silent":
                return b""
            if f.spec.kind == "serial_loss":
                keep = f.rng.random(len(data)) >= f.spec.severity
                data = bytes(b for b, k in zip(data, keep, strict=True) if k)
            else:
                hit = f.rng.random(len(data)) < f.spec.severity
                bits = f.rng.integers(0, 8, len(data))
                data = bytes(b ^ (1 << int(n)) if h else b for b, h, n in zip(data, hit, bits, strict=True))
        return data

    def write(self, data: bytes) -> None:
        data = self._mangle(data)
        if data:
            self._link.write(data)

    def read(self) -> bytes:
        return self._mangle(self._link.read())

    def __getattr__(self, name: str):
        return getattr(self._link, name)
