"""Motion capture: MAVLink on a real UDP socket, the cage -> NED convention, rate, latency, noise, dropouts."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.quaternion import QuaternionBase as Quaternion  # numpy dcm

from harness.cage import euler_to_quat
from harness.mocap import MocapConfig, MocapStream, UdpSender, cage_to_ned
from harness.sim import SimState
from harness.tof.ring import quat_to_matrix

EXACT = MocapConfig(position_noise_m=0.0, angle_noise_rad=0.0)


def state(t: float, position=(0.2, -0.3, 0.9), q=(1.0, 0.0, 0.0, 0.0)) -> SimState:
    zero = (0.0, 0.0, 0.0)
    return SimState(t, position, zero, q, zero, zero, zero, (0.0,) * 4, 16.0, 0.0, 0.0, 1.0, 0.0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def collect(config: MocapConfig, seconds: float, dt: float = 0.0005, **pose) -> list[bytes]:
    packets: list[bytes] = []
    stream = MocapStream(packets.append, config)
    for k in range(round(seconds / dt) + 1):
        stream.update(state(k * dt, **pose))
    return packets


def decode(packets: list[bytes]) -> list:
    parser = mavlink.MAVLink(None)
    return [m for p in packets for m in parser.parse_buffer(p) or []]


def test_packets_decode_with_pymavlink_on_a_real_udp_socket():
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    sender = UdpSender("127.0.0.1", port)
    stream = MocapStream(sender, EXACT)
    q = euler_to_quat(0.05, -0.1, 0.7)
    stream.set_marker((1.0, 0.5, 0.0))
    try:
        for k in range(40):
            stream.update(state(k * 0.001, (0.2, -0.3, 0.9), q))
        drone = conn.recv_match(type="ATT_POS_MOCAP", blocking=True, timeout=2)
        marker = conn.recv_match(type="LANDING_TARGET", blocking=True, timeout=2)
    finally:
        sender.close()
        conn.close()
    assert drone is not None and marker is not None
    assert drone.get_srcSystem() == 255
    assert (drone.x, drone.y, drone.z) == pytest.approx((-0.3, 0.2, -0.9), abs=1e-6)  # north, east, down
    assert list(drone.q) == pytest.approx(cage_to_ned((0, 0, 0), q)[1], abs=1e-6)
    assert math.isnan(drone.covariance[0])
    assert (marker.x, marker.y, marker.z) == pytest.approx((0.5, 1.0, 0.0), abs=1e-6)
    assert marker.frame == mavlink.MAV_FRAME_LOCAL_NED and marker.position_valid == 1
    assert marker.distance == pytest.approx(math.dist((0.2, -0.3, 0.9), (1.0, 0.5, 0.0)), abs=1e-5)


@settings(max_examples=100)
@given(roll=st.floats(-1.2, 1.2), pitch=st.floats(-1.2, 1.2), yaw=st.floats(-math.pi, math.pi))
def test_ned_quaternion_maps_the_frd_body_onto_the_same_physical_axes(roll, pitch, yaw):
    q_cage = euler_to_quat(roll, pitch, yaw)
    _, q_ned = cage_to_ned((0.0, 0.0, 0.0), q_cage)
    r_cage = quat_to_matrix(q_cage)  # FLU body -> ENU
    r_ned = np.array(Quaternion(list(q_ned)).dcm)  # pymavlink's own reading: FRD body -> NED
    enu_to_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_to_frd = np.diag([1, -1, -1])
    assert r_ned == pytest.approx(enu_to_ned @ r_cage @ flu_to_frd, abs=1e-9)
    # and in angles: roll kept, pitch flipped, yaw measured from north (the "simulated compass")
    r, p, y = Quaternion(list(q_ned)).euler
    assert (r, p) == pytest.approx((roll, -pitch), abs=1e-9)
    assert math.remainder(y - (math.pi / 2 - yaw), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_frames_are_captured_at_120_hz_and_sent_after_their_latency():
    sent_at: list[float] = []
    clock = [0.0]
    stream = MocapStream(lambda b: sent_at.append(clock[0]), MocapConfig(latency_s=0.004))
    frames = []
    for k in range(2001):
        clock[0] = k * 0.0005
        frames += stream.update(state(clock[0]))
    captures = [f.t_s for f in frames]
    assert len(frames) == 120  # captures at 0 .. 119/120 s, the last sent 4 ms later
    assert np.diff(captures) == pytest.approx(1 / 120, abs=1e-12)
    delays = np.array(sent_at) - np.array(captures)
    assert np.all(delays >= 0.004) and np.all(delays < 0.004 + 0.0005)


def test_pose_noise_statistics_match_their_config():
    cfg = MocapConfig(position_noise_m=0.0005, angle_noise_rad=0.002, seed=4)
    q_true = euler_to_quat(0.1, 0.2, -0.4)
    msgs = [m for m in decode(collect(cfg, 40.0, dt=1 / 240, q=q_true)) if m.get_type() == "ATT_POS_MOCAP"]
    pos = np.array([(m.x, m.y, m.z) for m in msgs])
    assert len(msgs) > 4000
    assert pos.mean(axis=0) == pytest.approx((-0.3, 0.2, -0.9), abs=3e-5)
    assert pos.std(axis=0) == pytest.approx([0.0005] * 3, rel=0.06)
    # attitude error as a rotation vector, per axis, in NED
    r_true = np.array(Quaternion(list(cage_to_ned((0, 0, 0), q_true)[1])).dcm)
    errs = []
    for m in msgs:
        d = np.array(Quaternion(list(m.q)).dcm) @ r_true.T
        errs.append([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    errs = np.array(errs) / 2  # small-angle rotation vector
    assert errs.std(axis=0) == pytest.approx([0.002] * 3, rel=0.08)


def test_dropouts_remove_that_many_frames_and_the_same_seed_gives_the_same_bytes():
    cfg = MocapConfig(dropout_prob=0.2, seed=9)
    packets = collect(cfg, 20.0, dt=1 / 240)
    types = [m.get_type() for m in decode(packets)]
    frames = 20 * 120
    assert types.count("ATT_POS_MOCAP") / frames == pytest.approx(0.8, abs=0.03)
    assert types.count("LANDING_TARGET") / frames == pytest.approx(0.8, abs=0.03)
    assert collect(cfg, 1.0) == collect(cfg, 1.0)
    assert collect(cfg, 1.0) != collect(MocapConfig(dropout_prob=0.2, seed=10), 1.0)


def test_config_rejects_nonsense():
    with pytest.raises(ValueError):
        MocapConfig(rate_hz=0.0)
    with pytest.raises(ValueError):
        MocapConfig(dropout_prob=1.0)


def test_flyhil_mocap_streams_in_real_time_until_ctrl_c():
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    # As from a terminal: a test run started in the background (`cmd &` in a script) inherits SIGINT ignored,
    # and Python keeps it ignored, so the command would never see the Ctrl-C this test sends.
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "mocap", "--udp", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        first = conn.recv_match(type="ATT_POS_MOCAP", blocking=True, timeout=30)
        assert first is not None
        t_wall0, t_us0 = time.monotonic(), first.time_usec
        last = first
        while time.monotonic() - t_wall0 < 1.0:
            last = conn.recv_match(type="ATT_POS_MOCAP", blocking=True, timeout=2) or last
        # real time: the stream's own clock advanced about as much as the wall clock did
        assert (last.time_usec - t_us0) / 1e6 == pytest.approx(time.monotonic() - t_wall0, abs=0.15)
        assert last.z == pytest.approx(-1.0, abs=0.3)  # hovering about 1 m up (down is negative)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
        conn.close()
    assert proc.returncode == 0, err
    assert "sent" in out and "Traceback" not in err
