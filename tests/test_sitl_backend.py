"""The SITL backend (harness/fc_sitl/backend.py): its packets and framing without a binary; with one
($FLYHIL_SITL, built as docs/sitl.md says), that it boots, answers MSP, flies and repeats itself."""

from __future__ import annotations

import hashlib
import math
import os
import struct

import numpy as np
import pytest

from harness.fc_sitl.backend import (
    BUILD_HINT,
    FDM,
    SERVO,
    MspFrames,
    cli_lines,
    euler_to_quat,
    fdm_packet,
    motors_from_servo,  # fmt: skip
    msp_v1,
    sitl_path,
)

SITL = os.environ.get("FLYHIL_SITL")
needs_sitl = pytest.mark.skipif(not SITL, reason=f"no SITL binary configured: {BUILD_HINT}")


def test_packet_sizes_are_3_5_7s():
    assert FDM.size == 136  # timestamp + 3 gyro + 3 acc + 4 quaternion + 3 velocity + 3 position doubles
    assert SERVO.size == 16


def test_servo_packet_order_is_the_gazebo_remap():
    # pwmCompleteMotorUpdate: motor_speed[3] = M1, [0] = M2, [1] = M3, [2] = M4
    assert motors_from_servo(SERVO.pack(0.2, 0.3, 0.4, 0.1)) == pytest.approx((0.1, 0.2, 0.3, 0.4))
    assert motors_from_servo(SERVO.pack(-0.5, 1.5, 0.0, 0.0)) == (0.0, 0.0, 1.0, 0.0)


def test_fdm_packet_from_the_sim():
    from harness.sim import Sim, SimConfig, Start

    sim = Sim(SimConfig())
    sim.reset(Start(rpy_rad=(0.0, 0.0, 0.0)))
    for _ in range(200):
        sim.step((0.0, 0.0, 0.0, 0.0))
    f = FDM.unpack(fdm_packet(sim, 1.25))
    assert f[0] == 1.25
    st = sim.state()
    # Gyro: FRD body rates, which the SITL turns into FLU (x, -y, -z) as the emulated chip reads them.
    assert (f[1], -f[2], -f[3]) == pytest.approx(st.body_rates_rps, abs=1e-9)
    # Accelerometer: after the SITL's negation, the FLU specific force (about +1 g on z at rest).
    assert (-f[4], -f[5], -f[6]) == pytest.approx(st.specific_force_mps2, abs=1e-6)
    assert -f[6] == pytest.approx(9.81, abs=0.1)
    assert sum(q * q for q in f[7:11]) == pytest.approx(1.0)


def test_quaternion_gives_the_sitls_attitude():
    # SKIP_IMU_CALC: roll = phi, pitch = -theta, yaw = psi (imu.c's rMat with rows [1][0], [2][0] negated).
    w, x, y, z = euler_to_quat(0.1, 0.2, 0.3)
    r20 = -2 * (x * z - w * y)
    r10 = -2 * (x * y + w * z)
    roll = math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    pitch = math.pi / 2 - math.acos(-r20)
    yaw = -math.atan2(r10, 1 - 2 * (y * y + z * z))
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.2, 0.3))


def test_msp_frame_counting():
    f = MspFrames(b">!")
    reply = b"$M>\x03\x01\x00\x01\x28\x2b"
    f.feed(b"junk" + reply[:4])
    assert f.count == 0
    f.feed(reply[4:] + b"$M!\x00\x05\x05")
    assert f.count == 2
    r = MspFrames(b"<")
    r.feed(msp_v1(105) + msp_v1(200, struct.pack("<8H", *[1500] * 8)))
    assert r.count == 2


def test_no_binary_says_how_to_build(monkeypatch, tmp_path):
    monkeypatch.delenv("FLYHIL_SITL", raising=False)
    with pytest.raises(ValueError, match="make TARGET=SITL"):
        sitl_path(None)
    with pytest.raises(ValueError, match="not an executable"):
        sitl_path(tmp_path / "nothing")


def test_cli_lines_carry_the_emulated_settings():
    from harness.fc.config import FcConfig

    lines = cli_lines(FcConfig())
    assert "feature RX_MSP" in lines and "aux 0 0 0 1700 2100 0 0" in lines
    assert "set min_throttle = 1045" in lines  # DShot600 idle 4.5 % on a target without DShot
    assert "set gyro_sync_denom = 4" in lines and "set pid_process_denom = 1" in lines
    assert "save" not in lines


@needs_sitl
def test_sitl_boots_and_answers_msp():
    from harness.fc_sitl.backend import SitlBoard
    from harness.sim import Sim, SimConfig, Start

    sim = Sim(SimConfig())
    sim.reset(Start())
    board = SitlBoard(sim, binary=SITL)
    try:
        board.run(0.5)
        assert board.servo_packets >= 990  # one PWM packet a 2 kHz step once the PID loop runs
        assert board.query(2) == b"BTFL"  # MSP_FC_VARIANT
        assert bytes(board.query(3)) == bytes([3, 5, 7])  # MSP_FC_VERSION
        assert board.query(4)[:4] == b"SITL"
        assert not board.armed()
    finally:
        board.close()


@needs_sitl
def test_sitl_flight_is_repeatable():
    from harness.fc_sitl.backend import sitl_factory
    from harness.flight import fly
    from harness.sim import Start
    from learner.onboard.loop import HOVER_HEIGHT_M, LoopConfig

    goal = np.array([0.0, 0.0, HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
    digests = []
    for _ in range(2):
        f = fly("pid", LoopConfig(config="mocapvel"), Start(position_m=(0.5, -0.5, None)), goal, 2.0, 0,
                fc_board=sitl_factory(SITL))  # fmt: skip
        digests.append(hashlib.sha256(np.array([r.position for r in f.records]).tobytes()).hexdigest())
    assert digests[0] == digests[1]
