"""MSP command ids (Betaflight 3.5 src/main/interface/msp_protocol.h) used by the harness and the onboard client."""

MSP_API_VERSION = 1
MSP_FC_VARIANT = 2
MSP_FC_VERSION = 3
MSP_BOARD_INFO = 4
MSP_BUILD_INFO = 5
MSP_NAME = 10
MSP_BATTERY_CONFIG = 32
MSP_MODE_RANGES = 34
MSP_SET_MODE_RANGE = 35
MSP_SET_ARMING_DISABLED = 99
MSP_STATUS = 101
MSP_RAW_IMU = 102
MSP_MOTOR = 104
MSP_RC = 105
MSP_ATTITUDE = 108
MSP_ALTITUDE = 109
MSP_ANALOG = 110
MSP_RC_TUNING = 111
MSP_PID = 112
MSP_BOXNAMES = 116
MSP_BOXIDS = 119
MSP_BATTERY_STATE = 130
MSP_STATUS_EX = 150
MSP_UID = 160
MSP_SET_RAW_RC = 200
MSP_ACC_TRIM = 240

# Betaflight 3.5's arming-disable flags (fc/runtime_config.h), bit by bit; 4.x inserted CRASH at bit 6, so
# names from 4.x clients are wrong here from bit 6 up.
ARMING_DISABLE_FLAG_NAMES = ("NOGYRO", "FAILSAFE", "RXLOSS", "BADRX", "BOXFAILSAFE", "RUNAWAY", "THROTTLE", "ANGLE",
                             "BOOTGRACE", "NOPREARM", "LOAD", "CALIB", "CLI", "CMS", "OSD", "BST", "MSP", "PARALYZE",
                             "GPS", "ARMSWITCH")  # fmt: skip


def arming_disable_flag_names(flags: int) -> list[str]:
    return [name for i, name in enumerate(ARMING_DISABLE_FLAG_NAMES) if flags & (1 << i)]
