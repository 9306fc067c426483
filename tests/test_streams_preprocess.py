"""Stream assembly and each preprocessing step against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from learner.model.inputs import obs_columns
from learner.onboard.devices import layout_path
from learner.onboard.preprocess import (
    BackwardDifference,
    LidarFilter,
    Preprocessor,
    lidar_velocity,
    mocap_position,
    normalise,
    paired_velocity,
    rotation_6d,
    to_heading_frame,
    yaw_of,
)
from learner.onboard.streams import CONFIGS, STREAMS, StreamBuffer, assemble
from learner.onboard.tof_layout import read_layout
from learner.training.figures import column_index
from learner.training.train import load_config


def quat_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def test_window_takes_the_eight_9ms_samples_of_the_step():
    buf = StreamBuffer(STREAMS["imu_acc"])
    for k in range(20):
        buf.push(k * 0.009, [k, 0, 1])
    samples, stale = buf.window(0.144)  # window (0.072, 0.144]: samples 9..16
    assert not stale
    assert samples[:, 0].tolist() == list(range(9, 17))


def test_missing_samples_are_padded_with_the_newest_and_under_half_is_stale():
    buf = StreamBuffer(STREAMS["mocap_pose"])
    for k in (0, 1, 2, 3, 4, 5):  # a short dropout: 6, 7, 8 never arrive
        buf.push(0.072 + k * 0.009 + 0.001, [k, 0, 0, 1, 0, 0, 0])
    samples, stale = buf.window(0.144)
    assert not stale
    assert samples[:, 0].tolist() == [0, 1, 2, 3, 4, 5, 5, 5]
    for k in range(3):  # the next step: only 3 of 8 arrive
        buf.push(0.144 + k * 0.009 + 0.001, [10 + k, 0, 0, 1, 0, 0, 0])
    samples, stale = buf.window(0.216)
    assert stale
    assert samples[:, 0].tolist() == [10, 11, 12, 12, 12, 12, 12, 12]


def test_slow_stream_holds_its_newest_sample_until_it_is_two_periods_old():
    buf = StreamBuffer(STREAMS["battery"])
    buf.push(0.1, [16.2])
    assert buf.window(0.5) == (pytest.approx(np.array([[16.2]])), False)
    assert buf.window(1.0)[1] is True


def test_out_of_order_samples_and_wrong_sizes_are_errors():
    buf = StreamBuffer(STREAMS["compass"])
    buf.push(1.0, [0.1])
    with pytest.raises(ValueError, match="arrived after"):
        buf.push(0.5, [0.1])
    with pytest.raises(ValueError, match="expected 1"):
        buf.push(2.0, [0.1, 0.2])


def test_configurations_choose_the_papers_streams():
    assert "mocap_velocity" in CONFIGS["mocapvel"] and "mocap_velocity" not in CONFIGS["mocap"]
    assert not any(s.startswith("mocap") for s in CONFIGS["lidarvel"])
    for streams in CONFIGS.values():
        assert "battery" in streams and "goal" in streams


def test_normalise_maps_limits_to_minus_one_and_one_and_clips():
    assert normalise([12.8, 14.8, 16.8, 20.0], 12.8, 16.8).tolist() == [-1.0, 0.0, 1.0, 1.0]


def test_rotation_6d_of_a_90_degree_yaw_by_hand():
    # Yaw 90 deg: body x -> cage y, body y -> cage -x.
    assert rotation_6d(quat_yaw(math.pi / 2)) == pytest.approx([0, 1, 0, -1, 0, 0], abs=1e-12)


@given(st.floats(-math.pi, math.pi))
def test_heading_frame_puts_the_nose_direction_on_x(yaw):
    nose = np.array([math.cos(yaw), math.sin(yaw), 0.3])
    assert to_heading_frame(nose, yaw) == pytest.approx([1.0, 0.0, 0.3], abs=1e-12)
    assert yaw_of(quat_yaw(yaw)) == pytest.approx(yaw, abs=1e-9)


def test_backward_difference_by_hand():
    d = BackwardDifference(lag=2)
    assert d(0.00, [0, 0, 0]).tolist() == [0, 0, 0]
    assert d(0.01, [0.01, 0, 0]) == pytest.approx([1.0, 0, 0])
    assert d(0.02, [0.03, 0, 0]) == pytest.approx([1.5, 0, 0])  # (0.03 - 0) / 0.02
    assert d(0.03, [0.04, 0, 0]) == pytest.approx([1.5, 0, 0])  # (0.04 - 0.01) / 0.02
    assert d(0.045, [0.07, 0, 0]) == pytest.approx([0.04 / 0.025, 0, 0])  # uneven spacing: true time


def test_a_stream_that_never_delivered_reads_level_not_nan():
    assert rotation_6d(np.zeros(4)).tolist() == [1, 0, 0, 0, 1, 0]


def test_lidar_moving_average_and_rate_by_hand():
    f = LidarFilter(n_sensors=1)
    for r in (1.0, 1.1, 1.2, 1.3):
        f([r])
    filtered, rate, _ = f([1.4])
    assert filtered == pytest.approx([(1 * 1.0 + 2 * 1.1 + 3 * 1.2 + 4 * 1.3 + 5 * 1.4) / 15])
    assert rate == pytest.approx([0.4 / (4 * 0.072)])


@given(st.floats(0.3, 2.5), st.floats(-0.5, 0.5))
def test_the_filtered_signals_rate_is_a_ramps_slope_once_its_window_is_full(start_m, speed_mps):
    """The paper's rates: backward differences of the moving average over its 5-reading window. On a ramp the
    average lags but keeps the slope, so from the ninth reading on the rate is the ramp's speed exactly."""
    f = LidarFilter(n_sensors=1)
    for k in range(9):
        *_, filtered_rate = f([start_m + speed_mps * 0.072 * k])
    assert filtered_rate == pytest.approx([speed_mps], abs=1e-9)


def test_lidar_invalid_reading_holds_the_last_valid_one():
    f = LidarFilter(n_sensors=2)
    f([1.0, 2.0])
    filtered, *_ = f([np.nan, 2.0])
    assert filtered == pytest.approx([1.0, 2.0])


@given(st.tuples(*[st.floats(-1.0, 1.0)] * 3))
def test_the_paired_velocity_is_exact_on_the_drones_ring_and_averages_out_opposite_errors(v):
    """Sensors of one axis (the same or the opposite way) averaged, then the axes fitted: the paper's velocity.
    A rate error seen by a sensor and, mirrored, by its opposite one cancels in the pair's average."""
    u = np.array([m.direction for m in read_layout(layout_path("flyhil_quad_tof.toml")).sensors])
    v = np.array(v)
    rates = -(u @ v)
    assert paired_velocity(rates, u) == pytest.approx(v, abs=1e-9)
    bias = np.zeros(len(u))
    bias[[0, 4]] = 0.3  # both x sensors read 0.3 m/s too fast: the x pair's mean speed is unbiased
    assert paired_velocity(rates + bias, u)[0] == pytest.approx(v[0], abs=1e-9)


def test_lidar_velocity_from_opposite_and_same_facing_sensors():
    u = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, 1], [0, 0, -1]], float)
    v = np.array([0.5, -0.2, 0.1])
    rates = -(u @ v)  # approaching what a sensor looks at shortens its range
    assert lidar_velocity(rates, u) == pytest.approx(v)


def test_preprocessor_mocapvel_layout_and_values():
    bufs = {name: StreamBuffer(spec) for name, spec in STREAMS.items()}
    yaw = math.pi / 2
    for k in range(8):
        t = 0.009 * (k + 1)
        bufs["mocap_pose"].push(t, [1.0, 0.5, 1.2, *quat_yaw(yaw)])
        bufs["mocap_velocity"].push(t, [0.0, 1.0, 0.0])
        bufs["imu_attitude"].push(t, [10.0, -5.0, 270.0])
        bufs["imu_acc"].push(t, [0.0, 0.0, 1.0])
    bufs["battery"].push(0.05, [14.8])
    bufs["goal"].push(0.07, [0, 0, 1, 1, 0, 0, 0])
    pre = Preprocessor("mocapvel")
    obs = pre(assemble(bufs, "mocapvel", 0.072))
    assert pre.slices == {"mocap_pose": (0, 72), "mocap_velocity": (72, 96), "imu_attitude": (96, 120),
                          "imu_acc": (120, 144), "battery": (144, 145)}  # fmt: skip
    pose = obs[0:9]
    # Cage (1.0, 0.5) seen from a drone facing +y: (0.5, -1.0) in its heading frame.
    assert pose[:3] == pytest.approx([0.5 / 2.2, -1.0 / 2.2, 0.0], abs=1e-6)
    assert obs[72:75] == pytest.approx([1.0 / 4.0, 0.0, 0.0], abs=1e-6)  # flying forward
    assert obs[96:99] == pytest.approx([10 / 180, -5 / 180, -90 / 180], abs=1e-6)  # yaw 270 -> -90
    assert obs[144] == pytest.approx(0.0)
    assert obs.dtype == np.float32 and np.all(np.abs(obs) <= 1.0)


def mocap_turn(yaws_deg: np.ndarray) -> tuple[np.ndarray, dict[str, tuple[int, int]]]:
    """Mocap observations of a drone at (1.0, 0.5, 1.2), rolled 10 and pitched -5 deg, turning through the given
    headings (one a step), as the tracker and MSP_ATTITUDE (0..360 deg) report them."""
    pre, rows = Preprocessor("mocap"), []
    for k, yaw in enumerate(yaws_deg):
        bufs = {name: StreamBuffer(spec) for name, spec in STREAMS.items()}
        for j in range(8):
            t = k * 0.072 + 0.009 * (j + 1)
            bufs["mocap_pose"].push(t, [1.0, 0.5, 1.2, *quat_yaw(math.radians(yaw))])
            bufs["imu_attitude"].push(t, [10.0, -5.0, yaw % 360])
            bufs["imu_acc"].push(t, [0.0, 0.0, 1.0])
        bufs["battery"].push(k * 0.072 + 0.05, [14.8])
        bufs["goal"].push(k * 0.072 + 0.07, [0, 0, 1, 1, 0, 0, 0])
        rows.append(pre(assemble(bufs, "mocap", (k + 1) * 0.072)))
    return np.array(rows), pre.slices


def test_the_mocap_model_sees_a_turn_through_180_degrees_without_the_imu_yaw_jump():
    """MSP_ATTITUDE's heading, normalised over -180..180 deg, jumps from one end to the other as the drone turns
    through 180 deg; the mocap preset leaves those columns out (DataConfig.imu_yaw), and keeps the roll and
    pitch, and the pose's rotation, which turns smoothly."""
    obs, slices = mocap_turn(np.arange(170.0, 191.0, 2.0))
    data = load_config("mocap").data
    assert not data.imu_yaw
    seen, full = obs[:, obs_columns(slices, data.streams, data.imu_yaw)], obs[:, obs_columns(slices, data.streams)]
    assert full.shape[1] - seen.shape[1] == 8  # one yaw per IMU sample
    assert np.abs(np.diff(full, axis=0)).max() > 1.9  # the jump, +1 to -1
    assert np.abs(np.diff(seen, axis=0)).max() < 0.05  # 2 deg a step, in the rotation's cos and sin
    imu = obs_columns(slices, ("imu_attitude",), imu_yaw=False)
    assert obs[:, imu] == pytest.approx(np.tile([10 / 180, -5 / 180], (len(obs), 8)), abs=1e-6)
    # The training figures name a column by its stream; the model's index of the second sample's roll:
    assert column_index("imu_attitude[3]", data.streams, slices, imu_yaw=False) == 72 + 2
    with pytest.raises(ValueError, match="does not see it"):
        column_index("imu_attitude[2]", data.streams, slices, imu_yaw=False)


def test_lidar_configs_need_the_sensor_directions():
    with pytest.raises(ValueError, match="directions"):
        Preprocessor("lidarvel")


@given(
    st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.05, 2.35),
    st.floats(-math.pi, math.pi), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
)  # fmt: skip
def test_mocap_position_undoes_the_preprocessing_of_the_newest_sample(x, y, z, yaw, roll, pitch):
    """The cage-frame position read back from an observation's mocap columns is the newest sample's, anywhere
    in the 3 x 3 m cage, for any heading and tilt (the heading comes from the rotation's first column, as
    yaw_of reads it)."""
    bufs = {name: StreamBuffer(spec) for name, spec in STREAMS.items()}
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
         cr * cp * sy - sr * sp * cy]  # fmt: skip
    for k in range(8):
        older = k < 7  # every sample but the newest elsewhere: the reading must be the newest's
        bufs["mocap_pose"].push(0.009 * (k + 1), [0.0 if older else x, -1.0 if older else y, 2.0 if older else z, *q])
        for name in ("mocap_velocity", "imu_attitude", "imu_acc"):
            bufs[name].push(0.009 * (k + 1), [0.0, 0.0, 1.0])
    bufs["battery"].push(0.05, [14.8])
    bufs["goal"].push(0.07, [0, 0, 1, 1, 0, 0, 0])
    pre = Preprocessor("mocapvel")
    obs = pre(assemble(bufs, "mocapvel", 0.072))
    start, stop = pre.slices["mocap_pose"]
    assert mocap_position(obs[start:stop]) == pytest.approx([x, y, z], abs=1e-5)
