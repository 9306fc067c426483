"""Betaflight 3.5's mode boxes (interface/msp_box.c, fc/rc_modes.h) and arming-disable flags (fc/runtime_config.h).

A box has an internal id (boxId_e order, which STATUS flag bits and BOXNAMES follow) and a permanent id
(what MSP_SET_MODE_RANGE and MSP_BOXIDS carry). Only the boxes 3.5's initActiveBoxIds enables for this board
are "active": it has an accelerometer but no baro, mag or GPS, flies DShot, logs to flash, has an OSD, a
camera-control pin and a VTX. The list is for the default features (AIRMODE off, ANTI_GRAVITY on, no GPS,
3D, LED_STRIP or TELEMETRY), as initActiveBoxIds computes it at boot.
"""

from __future__ import annotations

from learner.onboard.msp.commands import ARMING_DISABLE_FLAG_NAMES, arming_disable_flag_names  # noqa: F401 (re-exported)

# (name, permanent id) in boxId_e order, active ones only.
ACTIVE_BOXES: tuple[tuple[str, int], ...] = (
    ("ARM", 0),
    ("ANGLE", 1),
    ("HORIZON", 2),
    ("HEADFREE", 6),
    ("FAILSAFE", 27),
    ("HEADADJ", 7),
    ("BEEPER", 13),
    ("OSD DISABLE SW", 19),
    ("BLACKBOX", 26),
    ("AIR MODE", 28),
    ("FPV ANGLE MIX", 30),
    ("BLACKBOX ERASE (>30s)", 31),
    ("CAMERA CONTROL 1", 32),
    ("CAMERA CONTROL 2", 33),
    ("CAMERA CONTROL 3", 34),
    ("FLIP OVER AFTER CRASH", 35),
    ("PREARM", 36),
    ("VTX PIT MODE", 39),
    ("PARALYZE", 45),
    ("ACRO TRAINER", 47),  # USE_ACRO_TRAINER (flash > 64 KB) with an accelerometer
)
# Every box in 3.5.7's boxes[] table (findBoxByPermanentId finds these, active or not): 9, 14, 16, 18, 21,
# 22 and 38 were removed from the table.
KNOWN_PERMANENT_IDS = frozenset({*range(0, 47 + 1)} - {9, 14, 16, 18, 21, 22, 38})
BOXES_PER_PAGE = 32  # serializeBoxReply
BOX_ARM, BOX_ANGLE, BOX_HORIZON, BOX_FAILSAFE, BOX_AIRMODE, BOX_PREARM = 0, 1, 2, 27, 28, 36  # permanent ids

# Arming-disable flag bits, 3.5 numbering (4.x inserted CRASH at bit 6 and renumbered the rest).
ARMING_DISABLED_NO_GYRO = 1 << 0
ARMING_DISABLED_FAILSAFE = 1 << 1
ARMING_DISABLED_RX_FAILSAFE = 1 << 2  # "RXLOSS"
ARMING_DISABLED_BAD_RX_RECOVERY = 1 << 3
ARMING_DISABLED_BOXFAILSAFE = 1 << 4
ARMING_DISABLED_RUNAWAY_TAKEOFF = 1 << 5
ARMING_DISABLED_THROTTLE = 1 << 6
ARMING_DISABLED_ANGLE = 1 << 7
ARMING_DISABLED_BOOT_GRACE_TIME = 1 << 8
ARMING_DISABLED_NOPREARM = 1 << 9
ARMING_DISABLED_LOAD = 1 << 10
ARMING_DISABLED_CALIBRATING = 1 << 11
ARMING_DISABLED_CLI = 1 << 12
ARMING_DISABLED_CMS_MENU = 1 << 13
ARMING_DISABLED_OSD_MENU = 1 << 14
ARMING_DISABLED_BST = 1 << 15
ARMING_DISABLED_MSP = 1 << 16
ARMING_DISABLED_PARALYZE = 1 << 17
ARMING_DISABLED_GPS = 1 << 18
ARMING_DISABLED_ARM_SWITCH = 1 << 19
ARMING_DISABLE_FLAGS_COUNT = 20
