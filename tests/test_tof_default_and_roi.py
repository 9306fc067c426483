"""The VL53L1X's power-on timing is ST's default (100 ms, long mode), and its receiving ROI
narrows the cone as ST gives it: 27 degrees for the full 16x16 SPADs, about 15 degrees for 4x4."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.cage import CageConfig
from harness.tof import registers as R
from harness.tof.model import Obstacle, Scene, TofModelConfig, cone_fan, range_once, roi_fan, sensor_basis
from harness.tof.vl53l1x import VL53L1X, RangingSetup


def booted(setups: list) -> VL53L1X:
    dev = VL53L1X(measure=lambda setup: setups.append(setup) or _no_target())
    dev.set_xshut(True, 0.0)
    dev.advance(0.002)
    return dev


def _no_target():
    from harness.tof.vl53l1x import Ranging

    return Ranging(R.NO_TARGET_RANGE_MM, R.MSRCNOTARGET, 0.0, 0.0, 0.2, 255.0)


def test_the_power_on_configuration_ranges_in_long_mode_for_100_ms():
    image = R.power_on_image()
    assert R.distance_mode(image[R.RANGE_CONFIG__VCSEL_PERIOD_A]) == "long"
    assert R.timing_budget_s(image) == pytest.approx(0.100)
    setups: list[RangingSetup] = []
    dev = booted(setups)
    dev.i2c_write(bytes([0x00, R.SYSTEM__MODE_START, R.MODE_SINGLE_SHOT]), 0.002)
    dev.advance(0.002 + 0.0999)
    assert setups == []  # not before 100 ms (the old image decoded to 85.7 ms)
    dev.advance(0.002 + 0.1001)
    assert len(setups) == 1 and setups[0].budget_s == pytest.approx(0.100) and setups[0].mode == "long"


@given(x=st.integers(1, 16), y=st.integers(1, 16))
def test_a_ranging_latches_the_roi_it_starts_with(x, y):
    setups: list[RangingSetup] = []
    dev = booted(setups)
    dev.i2c_write(bytes([0x00, R.ROI_CONFIG__USER_ROI_REQUESTED_GLOBAL_XY_SIZE, (y - 1) << 4 | (x - 1)]), 0.002)
    dev.i2c_write(bytes([0x00, R.SYSTEM__MODE_START, R.MODE_SINGLE_SHOT]), 0.002)
    dev.advance(0.2)
    assert setups[0].roi == (max(x, 4), max(y, 4))  # the part's ROI is 4x4 at the least


def full_angle_deg(fan: np.ndarray, axis: int) -> float:
    return 2 * math.degrees(np.max(np.arctan2(np.abs(fan[:, axis]), fan[:, 2])))


def test_the_cone_is_27_degrees_at_16x16_and_about_15_at_4x4():
    assert full_angle_deg(roi_fan(27.0, (16, 16)), 0) == pytest.approx(27.0)
    assert full_angle_deg(roi_fan(27.0, (4, 4)), 0) == pytest.approx(15.0)
    assert np.array_equal(roi_fan(27.0, (16, 16)), cone_fan(27.0))  # the default ROI: the same rays, bit for bit


@given(a=st.integers(4, 16), b=st.integers(4, 16), other=st.integers(4, 16))
def test_a_smaller_roi_never_widens_the_cone_and_each_side_is_its_own(a, b, other):
    lo, hi = sorted((a, b))
    for axis, roi_lo, roi_hi in ((0, (lo, other), (hi, other)), (1, (other, lo), (other, hi))):
        assert full_angle_deg(roi_fan(27.0, roi_lo), axis) <= full_angle_deg(roi_fan(27.0, roi_hi), axis) + 1e-9
        assert 15.0 - 1e-9 <= full_angle_deg(roi_fan(27.0, roi_lo), axis) <= 27.0 + 1e-9
    assert full_angle_deg(roi_fan(27.0, (a, other)), 1) == pytest.approx(full_angle_deg(roi_fan(27.0, (other, a)), 0))


def test_a_target_10_degrees_off_axis_is_seen_by_the_full_roi_and_not_by_4x4():
    # Facing +x from 1.5 m before the wall; a box whose near edge is 8 degrees off the boresight at 0.5 m.
    box = Obstacle((0.5, 0.5 * math.tan(math.radians(8)), 0.9), (0.502, 0.4, 1.1), reflectance=0.5)  # a thin board
    scene = Scene(CageConfig(), TofModelConfig(obstacles=(box,)))
    origin, basis = np.array([0.0, 0.0, 1.0]), sensor_basis(np.array([1.0, 0.0, 0.0]))
    read = {}
    for roi in ((16, 16), (4, 4)):
        setup = RangingSetup("long", 0.05, 90.0, 0.25, roi)
        read[roi] = range_once(scene, origin, roi_fan(27.0, roi) @ basis, setup, 0.0, np.random.default_rng(0))
    assert read[(16, 16)].range_mm == pytest.approx(500, abs=60)  # the box, inside 13.5 degrees
    assert read[(4, 4)].range_mm == pytest.approx(1500, abs=60)  # the wall: 7.5 degrees misses the box
