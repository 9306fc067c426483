"""LiDAR faults, on the onboard side of the I2C bus: dead sensors, error statuses, stuck readings, ambient
light, NACKs and bus stalls.

`FaultyBus` wraps the smbus2-like bus the onboard driver is handed; the emulated VL53L1X parts and the bus
stay as they are. Sensor i is the part the harness's ring built i-th, at whatever address the driver gave it.
- tof_fail: the part NACKs every transaction (an OSError, EREMOTEIO, as a dead part on the Pi's adapter).
- tof_status_error: a result read carries device status 4 (the ULD's 2, signal fail) with probability
  `severity`; the driver reads it as no range.
- tof_stuck: every result read returns the result the part gave at the fault's start.
- tof_ambient: strong light lowers the signal-to-noise ratio, so the longest range a part returns falls from
  the datasheet's 3.6 m in the dark (long mode) towards its 0.73 m under strong ambient light (severity 1),
  linearly in severity; a valid range past it reads as signal fail.
- i2c_nack: any transaction is NACKed with probability `severity`.
- i2c_stall: a part holds SDA low: every transaction times out (TimeoutError, ETIMEDOUT, as the Pi's adapter
  reports a stuck bus) until the stall ends.
"""

from __future__ import annotations

import errno
from collections.abc import Sequence
from ctypes import memmove

from smbus2 import i2c_msg

from harness.faults.base import Fault, FlightClock, seeded
from harness.faults.spec import FaultSpec
from harness.i2c.bus import I2C_M_RD
from harness.tof import registers as R
from harness.tof.ring import TofRing

KINDS = {"tof_fail", "tof_status_error", "tof_stuck", "tof_ambient", "i2c_nack", "i2c_stall"}
DARK_MAX_RANGE_M = 3.6  # VL53L1X datasheet, long mode, no ambient light
STRONG_LIGHT_MAX_RANGE_M = 0.73  # the same, under strong ambient light
_STATUS_INDEX = R.RESULT__RANGE_STATUS.to_bytes(2, "big")
_RANGE_AT = R.RESULT__FINAL_CROSSTALK_CORRECTED_RANGE_MM_SD0 - R.RESULT__RANGE_STATUS


class FaultyBus:
    def __init__(self, bus, ring: TofRing, clock: FlightClock, specs: Sequence[FaultSpec], seed: int) -> None:
        self._bus = bus
        self._ring = ring
        self._clock = clock
        self._faults = seeded(specs, seed, KINDS)
        self._stuck: dict[int, bytes] = {}  # id(fault) -> the result it holds

    def _sensor(self, address: int) -> int | None:
        for i, dev in enumerate(self._ring.sensors):
            if dev.address == address:
                return i
        return None

    def i2c_rdwr(self, *msgs: i2c_msg) -> None:
        t = self._clock()
        active = [f for f in self._faults if f.active(t)]
        if not active:
            self._bus.i2c_rdwr(*msgs)
            return
        address = msgs[0].addr
        sensor = self._sensor(address)
        for f in active:
            kind = f.spec.kind
            if kind == "i2c_stall":
                raise TimeoutError(errno.ETIMEDOUT, "I2C bus stalled: SDA held low")
            if (kind == "i2c_nack" and f.rng.random() < f.spec.severity) or (
                kind == "tof_fail" and sensor == f.spec.param("sensor")
            ):
                raise OSError(errno.EREMOTEIO, f"I2C address 0x{address:02x} NACKed")
        self._bus.i2c_rdwr(*msgs)
        is_result = (
            len(msgs) == 2 and not msgs[0].flags & I2C_M_RD and bytes(msgs[0])[:2] == _STATUS_INDEX
            and msgs[1].flags & I2C_M_RD and msgs[1].len > _RANGE_AT + 1
        )  # fmt: skip
        if is_result:
            self._result(msgs[1], sensor, active)

    def _result(self, msg: i2c_msg, sensor: int | None, active: list[Fault]) -> None:
        data = bytearray(bytes(msg))
        for f in active:
            kind = f.spec.kind
            target = dict(f.spec.params).get("sensor")
            if target is not None and target != sensor:
                continue
            if kind == "tof_stuck":
                data[:] = self._stuck.setdefault(id(f), bytes(data))
            elif kind == "tof_status_error" and f.rng.random() < f.spec.severity:
                data[0] = (data[0] & 0xE0) | R.MSRCNOTARGET
            elif kind == "tof_ambient":
                reach = DARK_MAX_RANGE_M - f.spec.severity * (DARK_MAX_RANGE_M - STRONG_LIGHT_MAX_RANGE_M)
                range_mm = data[_RANGE_AT] << 8 | data[_RANGE_AT + 1]
                if data[0] & 0x1F == R.RANGECOMPLETE and range_mm > reach * 1000:
                    data[0] = (data[0] & 0xE0) | R.MSRCNOTARGET
        memmove(msg.buf, bytes(data), msg.len)

    def __getattr__(self, name: str):
        return getattr(self._bus, name)
