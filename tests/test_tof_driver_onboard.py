"""The onboard VL53L1X ring driver (learner/onboard/drivers/vl53l1x.py) against the emulated ring: bring-up and
addresses, ranges against the cage geometry, the bus time of a full read, faults and invalid statuses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from smbus2 import i2c_msg

from harness.cage import CageConfig, euler_to_quat
from harness.i2c import EmulatedLines, I2CBus, I2CBusConfig
from harness.tof import TofRing
from learner.onboard.drivers.vl53l1x import DEFAULT_ADDRESS, NO_READING, TofBootError, TofReadout, TofRingDriver

PERIOD_S = 0.072
# A full poll, per part: data ready (write 2, read 1), result (write 2, read 15), clear (write 3), each
# message 10 bit times for START and address, 9 per byte, 1 for the STOP: the driver's docstring.
BITS_PER_PART = (10 + 18 + 10 + 9 + 1) + (10 + 18 + 10 + 9 * 15 + 1) + (10 + 27 + 1)


@dataclass
class Rig:
    bus: I2CBus
    lines: EmulatedLines
    ring: TofRing
    driver: TofRingDriver

    def index(self, name: str) -> int:
        return [m.name for m in self.ring.layout.sensors].index(name)

    def step(self) -> TofReadout:
        """One model step: let a ranging period pass, then poll."""
        self.bus.sleep(PERIOD_S)
        return self.driver.poll()


class HeldLow:
    """XSHUT lines with one wire broken: that part never powers up, whatever the driver writes."""

    def __init__(self, lines: EmulatedLines, dead_line: int) -> None:
        self._lines = lines
        self._dead = dead_line

    def write(self, line: int, high: bool) -> None:
        self._lines.write(line, high and line != self._dead)


def make_rig(
    position=(0.3, -0.2, 0.5),
    yaw_deg: float = 0.0,
    bus_config: I2CBusConfig | None = None,
    dead_line: int | None = None,
    start: bool = True,
    **driver_kwargs,
) -> Rig:
    bus = I2CBus(bus_config)
    lines = EmulatedLines(bus, 24)
    ring = TofRing(bus, lines, seed=1)
    ring.set_pose(position, euler_to_quat(0.0, 0.0, math.radians(yaw_deg)))
    driven = lines if dead_line is None else HeldLow(lines, dead_line)
    driver = TofRingDriver(bus, driven, ring.layout, bus.sleep, **driver_kwargs)
    rig = Rig(bus, lines, ring, driver)
    if start:
        driver.boot(allow_missing=0 if dead_line is None else 1)
        driver.start()
    return rig


def plane_distance_m(rig: Rig, i: int) -> float | None:
    """Distance from sensor i along its boresight to the cage wall, floor or ceiling it faces squarely."""
    origin, axis = rig.ring.sensor_pose(i)
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) < 1 - 1e-9:
        return None  # a diagonal sensor sees the nearest point of its cone, not the boresight's
    lo, hi = CageConfig().bounds[k]
    return ((hi if axis[k] > 0 else lo) - origin[k]) / axis[k]


def test_boot_gives_every_sensor_its_own_address_and_leaves_none_at_0x29():
    rig = make_rig()
    assert rig.driver.addresses == tuple(range(0x30, 0x30 + 24))
    assert [s.address for s in rig.ring.sensors] == list(rig.driver.addresses)
    assert not rig.driver.faults
    with pytest.raises(OSError):
        rig.bus.i2c_rdwr(i2c_msg.write(DEFAULT_ADDRESS, b""))


def test_the_timing_budget_and_period_reach_the_parts():
    # The default configuration ranges for 100 ms every 100 ms; the driver's 50 ms every 72 ms shows in
    # when data is ready. Starting the 24 takes about 4.6 ms of bus time, so the last ends about 54.6 ms in.
    rig = make_rig(start=False)
    rig.driver.boot()
    t0 = rig.bus.now_s
    rig.driver.start()
    for at_s, expect_fresh in ((0.045, False), (0.060, True), (0.072 + 0.045, False), (0.072 + 0.060, True)):
        rig.bus.advance_to(t0 + at_s)
        assert rig.driver.poll().fresh.all() == expect_fresh, at_s
        assert not rig.driver.poll().fresh.any()  # each ranging is read once


@pytest.mark.parametrize(("position", "yaw_deg"), [((0.3, -0.2, 0.5), 0.0), ((-0.4, 0.6, 1.0), 90.0)])
def test_ranges_match_the_cage_geometry(position, yaw_deg):
    rig = make_rig(position, yaw_deg)
    got = rig.step()
    assert got.fresh.all() and got.answering.all()
    assert (got.status == 0).all()
    groups: dict[str, list[int]] = {}
    for i, mount in enumerate(rig.ring.layout.sensors):
        expected = plane_distance_m(rig, i)
        if expected is None:
            continue
        # 4 sigma of the emulated part: its noise grows with distance and as the surface reflects less,
        # plus its fixed offset (the datasheet's +-20 mm)
        assert got.ranges_m[i] == pytest.approx(expected, abs=0.02 + 0.03 * expected), mount.name
        groups.setdefault(mount.name.split("_")[0], []).append(i)
    assert {k: len(v) for k, v in groups.items()} == {"side": 4, "top": 8, "bottom": 8}
    for group in ("top", "bottom"):  # 8 parts facing the same plane: their mean beats down the noise
        i = groups[group]
        assert np.mean(got.ranges_m[i]) == pytest.approx(np.mean([plane_distance_m(rig, k) for k in i]), abs=0.025)
    assert np.mean(got.ranges_m[groups["bottom"]]) == pytest.approx(position[2] - 0.035, abs=0.015)


@pytest.mark.parametrize(
    ("clock_hz", "overhead_s"),
    [(400_000.0, 0.0), (400_000.0, 100e-6), (100_000.0, 0.0)],
    ids=["400kHz", "400kHz+pi-ioctl", "100kHz"],
)
def test_a_full_read_of_24_sensors_fits_one_72_ms_step(clock_hz, overhead_s):
    rig = make_rig(bus_config=I2CBusConfig(clock_hz=clock_hz, transaction_overhead_s=overhead_s))
    rig.bus.sleep(PERIOD_S)
    busy0, t0, n0 = rig.bus.busy_s, rig.bus.now_s, rig.bus.transactions
    got = rig.driver.poll()
    wire_s, took_s = rig.bus.busy_s - busy0, rig.bus.now_s - t0
    assert got.fresh.all()
    assert rig.bus.transactions - n0 == 3 * 24
    assert wire_s == pytest.approx(24 * BITS_PER_PART / clock_hz)
    assert took_s == pytest.approx(wire_s + 3 * 24 * overhead_s)
    if clock_hz == 400_000.0:
        assert wire_s == pytest.approx(0.0156)  # the figure in the driver's docstring
        assert took_s < 0.33 * PERIOD_S  # even with the Pi's ioctl cost, two thirds of the step are left
    else:
        assert wire_s == pytest.approx(0.0624)  # the Pi's default clock: why the drone must run 400 kHz
        assert PERIOD_S - wire_s < 0.010


def test_a_sensor_held_off_by_xshut_is_named_at_boot_and_the_others_work():
    dead = 5
    rig = make_rig(dead_line=dead, start=False)
    with pytest.raises(TofBootError) as err:
        rig.driver.boot()
    (fault,) = err.value.faults
    assert (fault.index, fault.name, fault.address) == (dead, "side_225", DEFAULT_ADDRESS)
    assert "ToF sensor 5 (side_225) at 0x29" in str(err.value)

    rig.driver.boot(allow_missing=1)
    rig.driver.start()
    got = rig.step()
    others = np.arange(24) != dead
    assert not got.answering[dead] and got.answering[others].all()
    assert math.isnan(got.ranges_m[dead]) and got.status[dead] == NO_READING and not got.fresh[dead]
    assert got.fresh[others].all() and np.isfinite(got.ranges_m[others]).all()
    live = [s.address for i, s in enumerate(rig.ring.sensors) if i != dead]
    assert len(set(live)) == 23 and rig.ring.sensors[dead].address is None


def test_a_sensor_lost_in_flight_is_flagged_and_the_loop_goes_on():
    rig = make_rig()
    lost = rig.index("top_112_5")
    assert rig.step().fresh.all()
    rig.lines.write(rig.ring.layout.sensors[lost].xshut_line, False)  # a connector shaken loose
    for _ in range(2):
        got = rig.step()
        assert not got.answering[lost] and math.isnan(got.ranges_m[lost]) and not got.fresh[lost]
        assert np.delete(got.fresh, lost).all() and np.isfinite(np.delete(got.ranges_m, lost)).all()
    fault = rig.driver.faults[lost]
    assert (fault.index, fault.address) == (lost, 0x30 + lost)
    assert "stopped answering" in fault.reason


@pytest.mark.parametrize(
    ("height_m", "statuses"),
    [(0.2, {"side": 0, "top": 2, "bottom": 0}), (0.043, {"side": 0, "top": 2, "bottom": 3})],
    ids=["ceiling-out-of-reach", "floor-in-contact"],
)
def test_invalid_statuses_read_nan_and_keep_the_status(height_m, statuses):
    # Low down the ceiling is beyond a long-mode part's reach (signal fail, ULD 2); 8 mm off the floor the
    # downward parts are in contact (below the minimum range, ULD 3).
    rig = make_rig((0.0, 0.0, height_m))
    got = rig.step()
    assert got.fresh.all()
    for i, mount in enumerate(rig.ring.layout.sensors):
        status = statuses[mount.name.split("_")[0]]
        assert got.status[i] == status, mount.name
        assert np.isfinite(got.ranges_m[i]) == (status == 0), mount.name


def test_short_mode_loses_the_far_wall():
    rig = make_rig((0.3, -0.2, 0.5), distance_mode="short", timing_budget_ms=20, period_ms=24)
    got = rig.step()
    near, far = rig.index("side_000"), rig.index("side_180")  # 1.125 m and 1.725 m; short mode sees ~1.3 m
    assert got.ranges_m[near] == pytest.approx(1.125, abs=0.04) and got.status[near] == 0
    assert got.status[far] == 2 and math.isnan(got.ranges_m[far])


def test_the_driver_waits_only_through_the_sleep_it_is_given(monkeypatch):
    def forbidden(_s: float) -> None:
        raise AssertionError("time.sleep called")

    monkeypatch.setattr("time.sleep", forbidden)
    slept: list[float] = []
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    ring = TofRing(bus, lines)

    def sleep(s: float) -> None:
        slept.append(s)
        bus.sleep(s)

    driver = TofRingDriver(bus, lines, ring.layout, sleep)
    driver.boot()
    driver.start()
    bus.sleep(PERIOD_S)
    assert driver.poll().fresh.all()
    assert slept and sum(slept) < bus.now_s


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"period_ms": 53}, "at least timing_budget_ms \\+ 4"),
        ({"distance_mode": "long", "timing_budget_ms": 20}, "in long mode"),
        ({"distance_mode": "medium"}, "distance_mode='medium'"),
        ({"first_address": 0x20}, "leave out 0x29"),
        ({"first_address": 0x70}, "0x08..0x77"),
    ],
)
def test_bad_settings_are_refused_up_front(kwargs, message):
    bus = I2CBus()
    ring = TofRing(bus, EmulatedLines(bus, 24))
    with pytest.raises(ValueError, match=message):
        TofRingDriver(bus, EmulatedLines(bus, 24), ring.layout, bus.sleep, **kwargs)


def test_poll_before_start_is_an_error():
    rig = make_rig(start=False)
    with pytest.raises(RuntimeError, match="start"):
        rig.driver.poll()
