"""Betaflight Configurator 10.5.1 (the 3.5 era) connecting, opening Setup and Configuration, saving and
rebooting: its request sequence, read from its public source (tag 10.5.1: src/js/serial_backend.js connect and
onConnect, the 100 ms live-status poll, src/js/tabs/setup.js, src/js/tabs/configuration.js load and save, with
MSPHelper.crunch's payload layouts for API 1.40), must get no '!' reply, and the saved change must survive the
reboot. Set payloads are what the configurator sends back: what it read, with its edits."""

from __future__ import annotations

import struct
import time

from fc_rig import Rig

from learner.onboard.msp import commands as c

CONNECT = [c.MSP_API_VERSION, c.MSP_FC_VARIANT, c.MSP_FC_VERSION, c.MSP_BUILD_INFO, c.MSP_BOARD_INFO, c.MSP_UID,
           c.MSP_NAME]  # fmt: skip
ON_CONNECT = [c.MSP_FEATURE_CONFIG, c.MSP_BATTERY_CONFIG, c.MSP_STATUS_EX, c.MSP_DATAFLASH_SUMMARY]
LIVE_STATUS = [c.MSP_BOXNAMES, c.MSP_STATUS_EX, c.MSP_ANALOG]
SETUP_TAB = [c.MSP_ACC_TRIM, c.MSP_STATUS, c.MSP_MIXER_CONFIG]
SETUP_POLL = [c.MSP_STATUS, c.MSP_ANALOG, c.MSP_ATTITUDE]  # no RAW_GPS: the board reports no GPS sensor
CONFIGURATION_TAB = [c.MSP_FEATURE_CONFIG, c.MSP_BEEPER_CONFIG, c.MSP_CF_SERIAL_CONFIG, c.MSP_BOARD_ALIGNMENT_CONFIG,
                     c.MSP_RX_MAP, c.MSP_MIXER_CONFIG, c.MSP_RSSI_CONFIG, c.MSP_MOTOR_CONFIG, c.MSP_COMPASS_CONFIG,
                     c.MSP_GPS_CONFIG, c.MSP_ACC_TRIM, c.MSP_ARMING_CONFIG, c.MSP_MOTOR_3D_CONFIG, c.MSP_RC_DEADBAND,
                     c.MSP_ADVANCED_CONFIG, c.MSP_SENSOR_CONFIG, c.MSP_SENSOR_ALIGNMENT, c.MSP_NAME,
                     c.MSP_VOLTAGE_METER_CONFIG, c.MSP_CURRENT_METER_CONFIG, c.MSP_RX_CONFIG]  # fmt: skip
# configuration.js save chain: set command <- the read whose fields it writes back (None: crunch sends nothing
# for API >= 1.36, as for the meter configs).
SAVE = [(c.MSP_SET_CF_SERIAL_CONFIG, c.MSP_CF_SERIAL_CONFIG), (c.MSP_SET_FEATURE_CONFIG, c.MSP_FEATURE_CONFIG),
        (c.MSP_SET_BEEPER_CONFIG, c.MSP_BEEPER_CONFIG), (c.MSP_SET_MIXER_CONFIG, c.MSP_MIXER_CONFIG),
        (c.MSP_SET_BOARD_ALIGNMENT_CONFIG, c.MSP_BOARD_ALIGNMENT_CONFIG), (c.MSP_SET_MOTOR_CONFIG, c.MSP_MOTOR_CONFIG),
        (c.MSP_SET_GPS_CONFIG, c.MSP_GPS_CONFIG), (c.MSP_SET_COMPASS_CONFIG, c.MSP_COMPASS_CONFIG),
        (c.MSP_SET_MOTOR_3D_CONFIG, c.MSP_MOTOR_3D_CONFIG), (c.MSP_SET_RC_DEADBAND, c.MSP_RC_DEADBAND),
        (c.MSP_SET_SENSOR_ALIGNMENT, c.MSP_SENSOR_ALIGNMENT), (c.MSP_SET_ADVANCED_CONFIG, c.MSP_ADVANCED_CONFIG),
        (c.MSP_SET_ACC_TRIM, c.MSP_ACC_TRIM), (c.MSP_SET_ARMING_CONFIG, c.MSP_ARMING_CONFIG),
        (c.MSP_SET_SENSOR_CONFIG, c.MSP_SENSOR_CONFIG), (c.MSP_SET_NAME, c.MSP_NAME),
        (c.MSP_SET_VOLTAGE_METER_CONFIG, None), (c.MSP_SET_CURRENT_METER_CONFIG, None),
        (c.MSP_SET_RX_CONFIG, c.MSP_RX_CONFIG), (c.MSP_EEPROM_WRITE, None)]  # fmt: skip


def set_rtc_payload() -> bytes:
    t = time.gmtime(0)
    return struct.pack("<H5B", t.tm_year, t.tm_mon, t.tm_mday, t.tm_hour, t.tm_min, t.tm_sec)


def test_configurator_connect_setup_save_and_reboot() -> None:
    rig = Rig()
    rig.fly(0.1)
    replies = []

    def ask(cmd: int, payload: bytes = b"") -> bytes:
        reply = rig.request(cmd, payload)
        replies.append((cmd, reply.direction))
        return reply.payload

    for cmd in CONNECT:
        ask(cmd)
    ask(c.MSP_SET_RTC, set_rtc_payload())
    for cmd in ON_CONNECT + LIVE_STATUS + SETUP_TAB + SETUP_POLL * 3 + LIVE_STATUS:
        ask(cmd)
    read = {cmd: ask(cmd) for cmd in CONFIGURATION_TAB}
    read[c.MSP_NAME] = b"HIL quad"  # the user's edits
    read[c.MSP_ARMING_CONFIG] = bytes((3, 0, 30))
    for set_cmd, get_cmd in SAVE:
        ask(set_cmd, read[get_cmd] if get_cmd is not None else b"")
    assert rig.request(c.MSP_REBOOT).direction == ">"  # MSP_SET_REBOOT in the configurator's names
    replies.append((c.MSP_REBOOT, ">"))
    assert rig.board.reboots == 1
    ask(c.MSP_STATUS)  # reinitialiseConnection polls STATUS until the board answers
    for cmd in CONNECT:
        ask(cmd)
    errors = [cmd for cmd, direction in replies if direction == "!"]
    assert errors == [], f"'!' replies to {errors}"
    assert len(replies) > 70
    assert rig.request(c.MSP_NAME).payload == b"HIL quad"
    assert rig.request(c.MSP_ARMING_CONFIG).payload == bytes((3, 0, 30))
