"""The optics: ranges against analytic plane distances, status codes, noise, and bad set-ups."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tof_driver import UldStyleDriver

from harness.cage import euler_to_quat
from harness.i2c import EmulatedLines, I2CBus
from harness.tof import Obstacle, TofModelConfig, TofRing
from harness.tof.model import range_once
from harness.tof.vl53l1x import RangingSetup
from learner.config import from_dict

QUIET = TofModelConfig(noise_floor_mm=0.0, noise_mm_per_m=0.0, offset_sigma_mm=0.0)
LONG_50MS = RangingSetup(mode="long", budget_s=0.05, sigma_thresh_mm=90.0, min_signal_mcps=1.0)
HALF_FOV = math.radians(27.0) / 2


def ring(config: TofModelConfig = QUIET, seed: int = 0) -> TofRing:
    bus = I2CBus()
    return TofRing(bus, EmulatedLines(bus, 24), config=config, seed=seed)


def index(r: TofRing, name: str) -> int:
    return [m.name for m in r.layout.sensors].index(name)


def measure(r: TofRing, name: str, setup: RangingSetup = LONG_50MS, rng_seed: int = 0):
    i = index(r, name)
    return range_once(r.scene, *r.rays(i), setup, r.offsets_mm[i], np.random.default_rng(rng_seed))


@settings(max_examples=60, deadline=None)
@given(
    height=st.floats(0.3, 1.0),
    tilt=st.floats(math.radians(13.6), math.radians(35.0)),
    tilt_dir=st.floats(-math.pi, math.pi),
    yaw=st.floats(-math.pi, math.pi),
    x=st.floats(-0.2, 0.2),
    y=st.floats(-0.2, 0.2),
)
def test_a_tilted_downward_sensor_sees_the_nearest_floor_point_in_its_cone(height, tilt, tilt_dir, yaw, x, y):
    r = ring()
    # tilt the body by `tilt` about a horizontal axis at `tilt_dir`, with any yaw
    roll, pitch = tilt * math.cos(tilt_dir), tilt * math.sin(tilt_dir)
    r.set_pose((x, y, height), euler_to_quat(roll, pitch, yaw))
    i = index(r, "bottom_022_5")
    origin, axis = r.sensor_pose(i)
    off_vertical = math.acos(-axis[2])
    # The cone's edge nearest the vertical is off it by (off_vertical - half FoV): the floor plane's distance.
    expected_mm = origin[2] / math.cos(off_vertical - HALF_FOV) * 1000
    got = measure(r, "bottom_022_5")
    assert got.raw_status == 9
    assert got.range_mm == pytest.approx(expected_mm, abs=1e-6)


@settings(deadline=None)
@given(x=st.floats(-1.0, 1.0), y=st.floats(-1.0, 1.0), z=st.floats(0.3, 1.1), yaw=st.sampled_from([0, 90, 180, 270]))
def test_level_sensors_read_the_perpendicular_plane_distance(x, y, z, yaw):
    r = ring()
    r.set_pose((x, y, z), euler_to_quat(0.0, 0.0, math.radians(yaw)))
    ex = 1.5 - x if yaw == 0 else (1.5 - y if yaw == 90 else (x + 1.5 if yaw == 180 else y + 1.5))
    front, up, down = measure(r, "side_000"), measure(r, "top_022_5"), measure(r, "bottom_022_5")
    assert front.range_mm == pytest.approx((ex - 0.075) * 1000, abs=1e-6)
    assert down.range_mm == pytest.approx((z - 0.035) * 1000, abs=1e-6)
    if up.raw_status == 9:
        assert up.range_mm == pytest.approx((2.4 - z - 0.035) * 1000, abs=1e-6)


def test_no_target_is_a_signal_fail_at_8191_mm_and_short_mode_cannot_see_far_walls():
    r = ring()
    r.set_pose((-1.2, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))  # the east wall is 2.6 m ahead of side_000
    short = RangingSetup(mode="short", budget_s=0.05, sigma_thresh_mm=90.0, min_signal_mcps=1.0)
    got = measure(r, "side_000", short)  # short mode reaches 1.3 m
    assert (got.raw_status, got.range_mm) == (4, 8191)
    assert measure(r, "side_000").raw_status == 9  # long mode (3.5 m) sees the foil at 2.6 m
    # Above the 1.2 m foil the wall is netting: the same wall is out of reach.
    r.set_pose((-1.2, 0.0, 2.0), (1.0, 0.0, 0.0, 0.0))  # lowest ray meets the wall at 1.38 m
    assert measure(r, "side_000").raw_status == 4


def test_below_minimum_reads_inaccurate_but_valid_and_contact_is_minclip():
    r = ring()
    r.set_pose((0.0, 0.0, 0.035 + 0.020), (1.0, 0.0, 0.0, 0.0))  # bottom sensors 20 mm above the floor
    got = measure(r, "bottom_022_5")
    assert got.raw_status == 9
    assert got.range_mm == pytest.approx(30.0)  # halfway between 20 mm and the 40 mm minimum
    r.set_pose((0.0, 0.0, 0.035 + 0.005), (1.0, 0.0, 0.0, 0.0))
    got = measure(r, "bottom_022_5")
    assert (got.raw_status, got.range_mm) == (8, 0.0)  # ULD status 3, below the minimum range


@pytest.mark.parametrize("where", ["in_obstacle", "below_floor", "beyond_wall"])
def test_a_sensor_inside_a_surface_gives_a_status_code_not_an_exception(where):
    box = Obstacle(min_m=(-0.5, -0.5, 0.0), max_m=(0.5, 0.5, 1.0))
    r = ring(TofModelConfig(obstacles=(box,)))
    pose = {"in_obstacle": (0.0, 0.0, 0.5), "below_floor": (1.0, 1.0, -0.2), "beyond_wall": (1.6, 1.0, 0.5)}[where]
    r.set_pose(pose, (1.0, 0.0, 0.0, 0.0))
    for name in ("side_000", "top_022_5", "bottom_022_5"):
        assert measure(r, name).raw_status == 8


def test_an_obstacle_in_front_is_seen_instead_of_the_wall():
    box = Obstacle(min_m=(0.5, -0.3, 0.0), max_m=(0.8, 0.3, 1.5), reflectance=0.5)
    r = ring(TofModelConfig(noise_floor_mm=0.0, noise_mm_per_m=0.0, offset_sigma_mm=0.0, obstacles=(box,)))
    r.set_pose((0.0, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))
    assert measure(r, "side_000").range_mm == pytest.approx((0.5 - 0.075) * 1000)


def test_range_noise_matches_the_model_and_grows_with_distance_and_shorter_budgets():
    cfg = TofModelConfig(offset_sigma_mm=0.0)
    r = ring(cfg)
    rng = np.random.default_rng(3)

    def spread(x: float, setup: RangingSetup) -> tuple[float, float]:
        r.set_pose((x, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))
        i = index(r, "side_000")
        readings = [range_once(r.scene, *r.rays(i), setup, 0.0, rng) for _ in range(2000)]
        return float(np.std([g.range_mm for g in readings])), readings[0].sigma_mm

    near, sigma_near = spread(0.9, LONG_50MS)  # 0.525 m to the foil
    far, sigma_far = spread(-1.0, LONG_50MS)  # 2.425 m
    fast, sigma_fast = spread(-1.0, RangingSetup("long", 0.02, 90.0, 1.0))
    d_far = 2.425
    assert sigma_far == pytest.approx(math.hypot(1.0, 5.0 * d_far), rel=1e-9)  # foil is 88 %: reach = R_mode
    for measured, model in ((near, sigma_near), (far, sigma_far), (fast, sigma_fast)):
        assert measured == pytest.approx(model, rel=0.08)
    assert near < far < fast


def bus_readings(seed: int, n: int = 5) -> list[int]:
    """n successive ranges of one sensor read over the bus, noise on."""
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    r = TofRing(bus, lines, config=TofModelConfig(), seed=seed)
    for line in range(1, 24):
        lines.write(line, False)
    r.set_pose((0.1, 0.2, 0.7), (1.0, 0.0, 0.0, 0.0))
    d = UldStyleDriver(bus)
    bus.sleep(0.002)
    d.sensor_init()
    d.set_timing_budget_ms(50)
    d.start_ranging()
    out = []
    for _ in range(n):
        d.wait_data_ready()
        out.append(d.result()["distance_mm"])
        d.clear_interrupt()
    return out


def test_same_seed_same_readings_and_parts_have_their_own_offsets():
    assert bus_readings(5) == bus_readings(5) != bus_readings(6)
    offsets = ring(TofModelConfig(), seed=5).offsets_mm
    assert len(set(offsets)) == 24
    assert np.std(offsets) == pytest.approx(5.0, rel=0.5)  # offset_sigma_mm, from 24 draws


def test_config_loads_from_toml_tables_with_obstacles_and_rejects_unknown_keys():
    raw = {"surfaces": {"floor": 0.5}, "obstacles": [{"min_m": [0.5, -0.3, 0.0], "max_m": [0.8, 0.3, 1.5]}]}
    cfg = from_dict(TofModelConfig, raw)
    assert cfg.surfaces.floor == 0.5
    assert cfg.obstacles == (Obstacle((0.5, -0.3, 0.0), (0.8, 0.3, 1.5)),)
    with pytest.raises(ValueError, match="unknown"):
        from_dict(TofModelConfig, {"obstacles": [{"min_m": [0, 0, 0], "max_m": [1, 1, 1], "colour": 1}]})


def test_the_paper_range_and_rate_end_to_end_over_the_bus():
    # The paper: readings between 0.05 and 3.50 m, each taking up to 50 ms. Long mode, 50 ms budget:
    # the foil 3.4 m away is still read (the cage is 3 m wide, so from near one wall to the other).
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    r = TofRing(bus, lines, config=QUIET)
    for line in range(1, 24):
        lines.write(line, False)
    r.set_pose((-1.5 + 0.025, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))
    d = UldStyleDriver(bus)
    bus.sleep(0.002)
    d.sensor_init()
    d.set_distance_mode(2)
    d.set_timing_budget_ms(50)
    d.set_inter_measurement_ms(55)
    d.start_ranging()
    d.wait_data_ready()
    d.clear_interrupt()
    d.wait_data_ready()
    got = d.result()
    assert got["status"] == 0
    assert got["distance_mm"] == pytest.approx((3.0 - 0.025 - 0.075) * 1000, abs=1)


def test_uld_offset_calibration_cancels_a_parts_offset():
    # ULD CalibrateOffset: zero the offsets, average 50 rangings at a known target, write (target - mean) * 4
    # to ALGO__PART_TO_PART_RANGE_OFFSET_MM; the part adds it to every range after.
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    cfg = TofModelConfig(noise_floor_mm=0.0, noise_mm_per_m=0.0, offset_sigma_mm=15.0)
    r = TofRing(bus, lines, config=cfg, seed=5)  # this seed: sensor 0 reads 12 mm short
    for line in range(1, 24):
        lines.write(line, False)
    r.set_pose((0.5, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))  # side_000: 925 mm to the east foil
    target_mm = 925
    assert abs(r.offsets_mm[0]) > 3  # this part reads noticeably off
    d = UldStyleDriver(bus)
    bus.sleep(0.002)
    d.sensor_init()
    for index in (0x001E, 0x0020, 0x0022):
        d.wr16(index, 0)
    d.start_ranging()

    def mean_of(n: int) -> float:
        values = []
        for _ in range(n):
            d.wait_data_ready()
            values.append(d.result()["distance_mm"])
            d.clear_interrupt()
        return sum(values) / n

    before = mean_of(50)
    assert before == pytest.approx(target_mm + r.offsets_mm[0], abs=1)
    d.wr16(0x001E, (round(target_mm - before) * 4) & 0xFFFF)
    assert mean_of(5) == pytest.approx(target_mm, abs=1)
