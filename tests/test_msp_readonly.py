"""Every read-only MSP command of Betaflight 3.5.7 (interface/msp.c) answered with its payload layout for this
target, set commands read back, the box list and page byte, 8-bit command numbers, and the eeprom across a
restart. Lengths are counted from 3.5.7's serializers (docs/msp.md)."""

from __future__ import annotations

import struct

import pytest
from fc_rig import Rig
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.fc import settings as fs
from harness.fc.board import Board
from harness.fc.settings import Eeprom
from harness.imu.icm20602 import Icm20602Config
from harness.sim import Sim, SimConfig, Start
from learner.onboard.msp import MspFrame, MspVersion
from learner.onboard.msp import commands as c

# command: payload length on this target (CLRACINGF7, 18 RC channels, 20 active boxes).
READ_ONLY_LENGTHS = {
    c.MSP_API_VERSION: 3, c.MSP_FC_VARIANT: 4, c.MSP_FC_VERSION: 3, c.MSP_BOARD_INFO: 4 + 2 + 1 + 1 + 11 + 11 + 1 + 32,
    c.MSP_BUILD_INFO: 26, c.MSP_ANALOG: 7, c.MSP_DEBUG: 8, c.MSP_UID: 12, c.MSP_FEATURE_CONFIG: 4,
    c.MSP_BEEPER_CONFIG: 9, c.MSP_BATTERY_STATE: 9, c.MSP_VOLTAGE_METERS: 12, c.MSP_CURRENT_METERS: 35,
    c.MSP_VOLTAGE_METER_CONFIG: 7, c.MSP_CURRENT_METER_CONFIG: 15, c.MSP_BATTERY_CONFIG: 7,
    c.MSP_TRANSPONDER_CONFIG: 1, c.MSP_OSD_CONFIG: 118, c.MSP_STATUS: 21, c.MSP_STATUS_EX: 21, c.MSP_RAW_IMU: 18,
    c.MSP_NAME: 0, c.MSP_SERVO: 16, c.MSP_SERVO_CONFIGURATIONS: 96, c.MSP_SERVO_MIX_RULES: 112, c.MSP_MOTOR: 16,
    c.MSP_RC: 36, c.MSP_ATTITUDE: 6, c.MSP_ALTITUDE: 6, c.MSP_SONAR_ALTITUDE: 4, c.MSP_BOARD_ALIGNMENT_CONFIG: 6,
    c.MSP_ARMING_CONFIG: 3, c.MSP_RC_TUNING: 14, c.MSP_PID: 15, c.MSP_PIDNAMES: 25, c.MSP_PID_CONTROLLER: 1,
    c.MSP_MODE_RANGES: 80, c.MSP_ADJUSTMENT_RANGES: 90, c.MSP_MOTOR_CONFIG: 6, c.MSP_COMPASS_CONFIG: 2,
    c.MSP_GPS_CONFIG: 4, c.MSP_RAW_GPS: 16, c.MSP_COMP_GPS: 5, c.MSP_GPSSVINFO: 1, c.MSP_ACC_TRIM: 4,
    c.MSP_MIXER_CONFIG: 2, c.MSP_RX_CONFIG: 30, c.MSP_FAILSAFE_CONFIG: 8, c.MSP_RXFAIL_CONFIG: 54,
    c.MSP_RSSI_CONFIG: 1, c.MSP_RX_MAP: 8, c.MSP_CF_SERIAL_CONFIG: 49, c.MSP_LED_COLORS: 64,
    c.MSP_LED_STRIP_CONFIG: 128, c.MSP_LED_STRIP_MODECOLOR: 144, c.MSP_DATAFLASH_SUMMARY: 13,
    c.MSP_BLACKBOX_CONFIG: 6, c.MSP_SDCARD_SUMMARY: 11, c.MSP_MOTOR_3D_CONFIG: 6, c.MSP_RC_DEADBAND: 5,
    c.MSP_SENSOR_ALIGNMENT: 3, c.MSP_ADVANCED_CONFIG: 18, c.MSP_FILTER_CONFIG: 28, c.MSP_PID_ADVANCED: 39,
    c.MSP_SENSOR_CONFIG: 3, c.MSP_VTX_CONFIG: 1, c.MSP_TX_INFO: 2, c.MSP_RTC: 0,
    c.MSP_BOXNAMES: None, c.MSP_BOXIDS: 20, c.MSP_DATAFLASH_READ: 4 + 128,
}  # fmt: skip


@pytest.fixture(scope="module")
def rig() -> Rig:
    r = Rig()
    r.fly(0.1)
    return r


def test_every_read_only_command_is_answered_with_its_layout(rig: Rig) -> None:
    assert len(READ_ONLY_LENGTHS) == 71  # + MSP_ESC_SENSOR_DATA, which answers '!' without FEATURE_ESC_SENSOR
    for number, length in READ_ONLY_LENGTHS.items():
        reply = rig.request(number)
        assert reply.direction == ">", number
        if length is not None:
            assert len(reply.payload) == length, (number, len(reply.payload))
    assert rig.request(c.MSP_ESC_SENSOR_DATA).direction == "!"


def test_values_from_the_config(rig: Rig) -> None:
    features = struct.unpack("<I", rig.request(c.MSP_FEATURE_CONFIG).payload)[0]
    assert features & fs.FEATURE_RX_MSP and not features & fs.FEATURE_RX_SERIAL
    assert rig.request(c.MSP_RX_MAP).payload == bytes((0, 1, 3, 2, 4, 5, 6, 7))  # AETR1234
    assert struct.unpack("<3H", rig.request(c.MSP_MOTOR_CONFIG).payload) == (1070, 2000, 1000)
    adv = rig.request(c.MSP_ADVANCED_CONFIG).payload
    assert adv[1] == 4 and adv[3] == fs.PWM_PROTOCOL.index("DSHOT600") and struct.unpack_from("<H", adv, 6)[0] == 450
    rx = rig.request(c.MSP_RX_CONFIG).payload
    assert struct.unpack_from("<HHH", rx, 1) == (1900, 1500, 1050) and struct.unpack_from("<HH", rx, 8) == (885, 2115)
    assert rig.request(c.MSP_PIDNAMES).payload == b"ROLL;PITCH;YAW;LEVEL;MAG;"
    filt = rig.request(c.MSP_FILTER_CONFIG).payload
    assert filt[0] == 100 and struct.unpack_from("<HH", filt, 20) == (100, 300)
    info = rig.request(c.MSP_BOARD_INFO).payload
    assert info[9:19] == b"CLRACINGF7" and info[19] == 10 and info[20:30] == b"CLRACINGF7" and info[30] == 0


def test_boxes_and_page_byte(rig: Rig) -> None:
    names = rig.request(c.MSP_BOXNAMES).payload.decode().split(";")[:-1]
    ids = list(rig.request(c.MSP_BOXIDS).payload)
    assert names[-1] == "ACRO TRAINER" and ids[-1] == 47 and len(names) == len(ids) == 20
    assert rig.request(c.MSP_BOXNAMES, b"\x00").payload == rig.request(c.MSP_BOXNAMES).payload
    assert rig.request(c.MSP_BOXNAMES, b"\x01").payload == b""  # 20 boxes: page 1 is empty
    assert rig.request(c.MSP_BOXIDS, b"\x01").payload == b""
    assert rig.request(c.MSP_SET_MODE_RANGE, bytes((5, 47, 2, 40, 48))).direction == ">"
    assert rig.request(c.MSP_MODE_RANGES).payload[20:24] == bytes((47, 2, 40, 48))
    assert rig.request(c.MSP_SET_MODE_RANGE, bytes((5, 9, 2, 40, 48))).direction == "!"  # CAMTRIG: removed


STATIC = (c.MSP_API_VERSION, c.MSP_FC_VARIANT, c.MSP_FC_VERSION, c.MSP_BOARD_INFO, c.MSP_BUILD_INFO, c.MSP_UID,
          c.MSP_PIDNAMES, c.MSP_FEATURE_CONFIG, c.MSP_RX_MAP, c.MSP_PID, c.MSP_ADVANCED_CONFIG)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    low=st.sampled_from(STATIC),
    high=st.integers(1, 255),
    version=st.sampled_from([MspVersion.V2, MspVersion.V2_OVER_V1]),
)
def test_v2_command_numbers_are_taken_as_8_bits(rig: Rig, low: int, high: int, version: MspVersion) -> None:
    number = high << 8 | low
    want = rig.board.fc.msp.process(MspFrame(low, b"", "<", version))
    got = rig.board.fc.msp.process(MspFrame(number, b"", "<", version))
    header = 6 if version == MspVersion.V2 else 5 + 3
    assert got[header:-2] == want[header:-2] and got[2:3] == b">"  # the same payload; the number kept


def test_v2_high_byte_over_the_wire(rig: Rig) -> None:
    reply = rig.request(0x1002, version=MspVersion.V2)
    assert reply.direction == ">" and reply.cmd == 0x1002 and reply.payload == b"BTFL"


SET_READ_BACK = [  # set command, payload, read command, expected read-back (prefix)
    (c.MSP_SET_PID, bytes(range(30, 45)), c.MSP_PID, bytes(range(30, 45))),
    (c.MSP_SET_FEATURE_CONFIG, struct.pack("<I", 0x30404000), c.MSP_FEATURE_CONFIG, struct.pack("<I", 0x30404000)),
    (c.MSP_SET_MOTOR_CONFIG, struct.pack("<3H", 1100, 1950, 990), c.MSP_MOTOR_CONFIG,
     struct.pack("<3H", 1100, 1950, 990)),
    (c.MSP_SET_ARMING_CONFIG, bytes((7, 0, 40)), c.MSP_ARMING_CONFIG, bytes((7, 0, 40))),
    (c.MSP_SET_BOARD_ALIGNMENT_CONFIG, struct.pack("<3h", -5, 3, 90), c.MSP_BOARD_ALIGNMENT_CONFIG,
     struct.pack("<3h", -5, 3, 90)),
    (c.MSP_SET_MIXER_CONFIG, bytes((3, 1)), c.MSP_MIXER_CONFIG, bytes((3, 1))),
    (c.MSP_SET_RSSI_CONFIG, bytes((8,)), c.MSP_RSSI_CONFIG, bytes((8,))),
    (c.MSP_SET_ACC_TRIM, struct.pack("<2h", 12, -7), c.MSP_ACC_TRIM, struct.pack("<2h", 12, -7)),
    (c.MSP_SET_NAME, b"Quad", c.MSP_NAME, b"Quad"),
    (c.MSP_SET_RX_MAP, bytes((1, 0, 3, 2, 4, 5, 6, 7)), c.MSP_RX_MAP, bytes((1, 0, 3, 2, 4, 5, 6, 7))),
    (c.MSP_SET_FAILSAFE_CONFIG, struct.pack("<BBHBHB", 8, 20, 1100, 1, 50, 0), c.MSP_FAILSAFE_CONFIG,
     struct.pack("<BBHBHB", 8, 20, 1100, 1, 50, 0)),
    (c.MSP_SET_RC_DEADBAND, struct.pack("<3BH", 3, 4, 40, 60), c.MSP_RC_DEADBAND, struct.pack("<3BH", 3, 4, 40, 60)),
    (c.MSP_SET_MOTOR_3D_CONFIG, struct.pack("<3H", 1400, 1520, 1450), c.MSP_MOTOR_3D_CONFIG,
     struct.pack("<3H", 1400, 1520, 1450)),
    (c.MSP_SET_SENSOR_ALIGNMENT, bytes((2, 3, 0)), c.MSP_SENSOR_ALIGNMENT, bytes((2, 3, 0))),
    (c.MSP_SET_SENSOR_CONFIG, bytes((0, 1, 1)), c.MSP_SENSOR_CONFIG, bytes((0, 1, 1))),
    (c.MSP_SET_BATTERY_CONFIG, struct.pack("<3BHBB", 32, 42, 34, 1300, 1, 1), c.MSP_BATTERY_CONFIG,
     struct.pack("<3BHBB", 32, 42, 34, 1300, 1, 1)),
    (c.MSP_SET_BEEPER_CONFIG, struct.pack("<IBI", 5, 2, 3), c.MSP_BEEPER_CONFIG, struct.pack("<IBI", 5, 2, 3)),
    (c.MSP_SET_COMPASS_CONFIG, struct.pack("<h", 12), c.MSP_COMPASS_CONFIG, struct.pack("<h", 12)),
    (c.MSP_SET_GPS_CONFIG, bytes((1, 2, 0, 1)), c.MSP_GPS_CONFIG, bytes((1, 2, 0, 1))),
    (c.MSP_SET_RXFAIL_CONFIG, struct.pack("<BBH", 5, 2, 1200), c.MSP_RXFAIL_CONFIG, None),
    (c.MSP_SET_ADJUSTMENT_RANGE, bytes((2, 1, 3, 10, 20, 5, 0)), c.MSP_ADJUSTMENT_RANGES, None),
    (c.MSP_SET_VOLTAGE_METER_CONFIG, bytes((10, 100, 11, 2)), c.MSP_VOLTAGE_METER_CONFIG,
     bytes((1, 5, 10, 0, 100, 11, 2))),
    (c.MSP_SET_CURRENT_METER_CONFIG, struct.pack("<Bhh", 10, 400, -3), c.MSP_CURRENT_METER_CONFIG,
     bytes((2,)) + struct.pack("<BBBhh", 6, 10, 1, 400, -3)),
    (c.MSP_SET_BLACKBOX_CONFIG, struct.pack("<3BH", 0, 1, 1, 16), c.MSP_BLACKBOX_CONFIG,
     struct.pack("<4BH", 1, 0, 1, 4, 16)),
]  # fmt: skip


@pytest.mark.parametrize("set_cmd,payload,get_cmd,want", SET_READ_BACK, ids=[str(x[0]) for x in SET_READ_BACK])
def test_set_commands_read_back(set_cmd: int, payload: bytes, get_cmd: int, want: bytes | None) -> None:
    rig = _RIG()
    assert rig.request(set_cmd, payload).direction == ">"
    got = rig.request(get_cmd).payload
    if set_cmd == c.MSP_SET_RXFAIL_CONFIG:
        assert got[15:18] == struct.pack("<BH", 2, 1200)
    elif set_cmd == c.MSP_SET_ADJUSTMENT_RANGE:
        assert got[12:18] == bytes((1, 3, 10, 20, 5, 0))
    else:
        assert got[: len(want)] == want


def test_round_trips_of_the_long_layouts() -> None:
    rig = _RIG()
    for get_cmd, set_cmd, at in ((c.MSP_RC_TUNING, c.MSP_SET_RC_TUNING, 2), (c.MSP_RX_CONFIG, c.MSP_SET_RX_CONFIG, 2),
                                 (c.MSP_ADVANCED_CONFIG, c.MSP_SET_ADVANCED_CONFIG, 2),
                                 (c.MSP_FILTER_CONFIG, c.MSP_SET_FILTER_CONFIG, 2),
                                 (c.MSP_PID_ADVANCED, c.MSP_SET_PID_ADVANCED, 8),
                                 (c.MSP_CF_SERIAL_CONFIG, c.MSP_SET_CF_SERIAL_CONFIG, 2)):  # fmt: skip
        before = bytearray(rig.request(get_cmd).payload)
        before[at] = (before[at] + 1) % 50 + 1  # one field changed (3.5.7 stores it as sent)
        assert rig.request(set_cmd, bytes(before)).direction == ">", set_cmd
        assert rig.request(get_cmd).payload == bytes(before), get_cmd


def _RIG() -> Rig:
    return Rig()


def _board(path) -> Board:
    sim = Sim(SimConfig(dt_s=0.0005))
    sim.reset(Start())
    return Board(sim, None, Icm20602Config(seed=0), eeprom=Eeprom(path))


def test_eeprom_write_survives_a_restart(tmp_path) -> None:
    path = tmp_path / "eeprom.json"
    rig = Rig()
    rig.board = _board(path)
    rig.fc = rig.board.fc
    rig.fc.port = rig.pipe.fc_port
    rig.pipe._clock = lambda: rig.board.time_s
    assert rig.request(c.MSP_SET_PID, bytes((60, 40, 30, 55, 45, 28, 70, 40, 0, 50, 50, 75, 40, 0, 0))).direction == ">"
    assert rig.request(c.MSP_SET_NAME, b"paper").direction == ">"
    assert not path.exists()
    assert rig.request(c.MSP_EEPROM_WRITE).direction == ">"
    assert path.exists()
    again = _board(path)  # a new FC process: it boots from the file
    assert again.fc.settings.name == "paper"
    assert again.fc.config.pid_roll[:3] == (60, 40, 30)  # and flies with it
    assert again.fc.msp.process(MspFrame(c.MSP_PID))[5:8] == bytes((60, 40, 30))


def test_eeprom_write_is_refused_when_armed() -> None:
    rig = Rig()
    rig.boot_and_arm()
    assert rig.request(c.MSP_EEPROM_WRITE).direction == "!"


def test_reboot_keeps_saved_and_drops_unsaved() -> None:
    rig = Rig()
    rig.request(c.MSP_SET_NAME, b"kept")
    rig.request(c.MSP_EEPROM_WRITE)
    rig.request(c.MSP_SET_NAME, b"lost")
    assert rig.request(c.MSP_REBOOT).payload == b"\x00"
    assert rig.board.reboots == 1
    assert rig.request(c.MSP_NAME).payload == b"kept"
    assert rig.request(c.MSP_REBOOT, b"\x05").direction == "!"  # no such reboot mode


def test_reboot_character_when_disarmed() -> None:
    rig = Rig()
    rig.sending = False
    rig.pipe.write(b"R")
    rig.fly(0.3)  # 100 ms of quiet, then the reboot
    assert rig.board.reboots == 1
    assert rig.request(c.MSP_API_VERSION).direction == ">"
