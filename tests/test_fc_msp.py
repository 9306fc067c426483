"""MSP replies of the emulated FC, byte layouts against the reference (betaflight-msp.md), and bad input."""

from __future__ import annotations

import struct

import pytest
from fc_rig import Rig

from harness.fc.boxes import ACTIVE_BOXES, ARMING_DISABLED_MSP
from learner.onboard.msp import MspFrame, MspVersion, encode
from learner.onboard.msp import commands as c


@pytest.fixture(scope="module")
def armed() -> Rig:
    rig = Rig()
    rig.boot_and_arm()
    return rig


def test_identity(armed: Rig) -> None:
    assert armed.request(c.MSP_API_VERSION).payload == bytes((0, 1, 40))
    assert armed.request(c.MSP_FC_VARIANT).payload == b"BTFL"
    assert armed.request(c.MSP_FC_VERSION).payload == bytes((3, 5, 7))
    assert len(armed.request(c.MSP_BUILD_INFO).payload) == 11 + 8 + 7
    info = armed.request(c.MSP_BOARD_INFO).payload
    assert info[:4] == b"CLR7" and info[8] == len(b"CLRACINGF7") and info[9:19] == b"CLRACINGF7"
    assert len(armed.request(c.MSP_UID).payload) == 12


def test_status_layouts(armed: Rig) -> None:
    for cmd in (c.MSP_STATUS, c.MSP_STATUS_EX):
        p = armed.request(cmd).payload
        assert len(p) == 21
        _cycle, _i2c, sensors, boxflags = struct.unpack_from("<HHHI", p)
        assert sensors == 0b100001  # acc, gyro
        assert boxflags & 1 and boxflags & 2  # ARM and ANGLE (box order: ARM;ANGLE;...)
        assert p[15] == 0 and p[16] == 20  # no extra flag bytes; 20 arming-disable flags in 3.5
        assert struct.unpack_from("<I", p, 17)[0] == 0
    assert armed.request(c.MSP_STATUS_EX).payload[13] == 3  # profile count


def test_sensor_and_rc_layouts(armed: Rig) -> None:
    imu = struct.unpack("<9h", armed.request(c.MSP_RAW_IMU).payload)
    assert 480 < imu[2] < 545  # 512 per g on z, on the floor
    att = struct.unpack("<3h", armed.request(c.MSP_ATTITUDE).payload)
    assert abs(att[0]) < 20 and abs(att[1]) < 20 and 0 <= att[2] < 360
    _alt, vario = struct.unpack("<ih", armed.request(c.MSP_ALTITUDE).payload)
    assert vario == 0
    vbat, _mah, _rssi, _amps = struct.unpack("<BHHh", armed.request(c.MSP_ANALOG).payload)
    assert 150 < vbat < 170  # 4S full: 0.1 V units
    cells, _cap, v, _mah2, _amps2, state = struct.unpack("<BHBHhB", armed.request(c.MSP_BATTERY_STATE).payload)
    assert cells == 4 and state == 0 and v == vbat
    assert struct.unpack("<BBBHBB", armed.request(c.MSP_BATTERY_CONFIG).payload)[:3] == (33, 43, 35)
    rc = struct.unpack("<18H", armed.request(c.MSP_RC).payload)
    assert rc[:5] == (1500, 1500, 1500, 1000, 1900)  # Betaflight order: roll, pitch, yaw, throttle, AUX1
    assert armed.request(c.MSP_RC_TUNING).payload == struct.pack("<8BH4B", 100, 0, 70, 70, 70, 10, 50, 0, 1650,
                                                                  0, 100, 100, 0)  # fmt: skip
    assert armed.request(c.MSP_PID).payload == bytes((46, 45, 25, 50, 50, 27, 65, 45, 0, 50, 50, 75, 40, 0, 0))
    motors = struct.unpack("<8H", armed.request(c.MSP_MOTOR).payload)
    assert all(1001 <= m <= 1100 for m in motors[:4]) and motors[4:] == (0, 0, 0, 0)  # idle, DShot scaled
    names = armed.request(c.MSP_BOXNAMES).payload.decode().split(";")[:-1]
    ids = armed.request(c.MSP_BOXIDS).payload
    assert names[:2] == ["ARM", "ANGLE"] and list(ids) == [pid for _, pid in ACTIVE_BOXES]
    assert armed.request(c.MSP_ACC_TRIM).payload == bytes(4)


def test_mode_ranges_round_trip() -> None:
    rig = Rig()
    ranges = rig.request(c.MSP_MODE_RANGES).payload
    assert len(ranges) == 80 and ranges[:8] == bytes((0, 0, 32, 48, 1, 1, 0, 48))
    assert rig.request(c.MSP_SET_MODE_RANGE, bytes((2, 2, 2, 10, 20))).direction == ">"
    assert rig.request(c.MSP_MODE_RANGES).payload[8:12] == bytes((2, 2, 10, 20))
    assert rig.request(c.MSP_SET_MODE_RANGE, bytes((20, 0, 0, 0, 0))).direction == "!"  # slot out of range
    assert rig.request(c.MSP_SET_MODE_RANGE, bytes((3, 38, 0, 0, 0))).direction == "!"  # no such box


def test_bad_input() -> None:
    rig = Rig()
    rig.sending = False
    assert rig.request(c.MSP_SET_RAW_RC, struct.pack("<19H", *[1500] * 19)).direction == "!"  # > 18 channels
    unknown = rig.request(63)  # no handler in 3.5.7 (77 is MSP_RXFAIL_CONFIG)
    assert unknown.direction == "!" and unknown.payload == b""
    v2 = rig.request(c.MSP_FC_VARIANT, version=MspVersion.V2)
    assert v2.version == MspVersion.V2 and v2.payload == b"BTFL"
    v21 = rig.request(c.MSP_FC_VARIANT, version=MspVersion.V2_OVER_V1)
    assert v21.version == MspVersion.V2_OVER_V1 and v21.payload == b"BTFL"
    # A bad checksum gets no reply; the next good frame does.
    bad = bytearray(encode(MspFrame(c.MSP_API_VERSION)))
    bad[-1] ^= 0x55
    rig.replies.clear()
    rig.pipe.write(bytes(bad) + b"\x00garbage$M\x00")  # a dangling "$M" would eat the next frame, as on 3.5
    rig.fly(0.05)
    assert rig.replies == []
    assert rig.request(c.MSP_API_VERSION).direction == ">"
    # Out-of-range pulses: constrained to 750..2250, then invalid (outside 885..2115): held, then rxfail values.
    rig.sending = True
    rig.channels = [3000, 1500, 1000, 1500, 1000, 1500, 1500, 1500]
    rig.fly(0.1)
    assert rig.fc.rc_data[0] == 1500  # still the held value
    rig.fly(0.4)
    assert rig.fc.rc_data[0] == 1500 and rig.fc.rc_data[3] == 885  # all channels to rxfail (flight channel bad)


def test_set_arming_disabled(armed: Rig) -> None:
    assert armed.request(c.MSP_SET_ARMING_DISABLED, b"\x01").direction == ">"
    assert not armed.fc.armed and armed.fc.arming_disable_flags & ARMING_DISABLED_MSP
    armed.request(c.MSP_SET_ARMING_DISABLED, b"\x00")
    assert not armed.fc.arming_disable_flags & ARMING_DISABLED_MSP
