"""VL53L1X register facts: the indexes the emulation acts on (named as ST's vl53l1_register_map.h names
them), the power-on register image, the range-status codes and the timing-budget encoding.

Sources: the project's VL53L1X reference notes and register map (kept outside the repository; docs/devices.md)
and ST's ULD; where they and the real part differ the real part wins, and the difference is noted at the value.
"""

from __future__ import annotations

SOFT_RESET = 0x0000
I2C_SLAVE__DEVICE_ADDRESS = 0x0001
OSC_MEASURED__FAST_OSC__FREQUENCY = 0x0006  # u16, MHz in 4.12 fixed point
VHV_CONFIG__TIMEOUT_MACROP_LOOP_BOUND = 0x0008
VHV_CONFIG__INIT = 0x000B
GLOBAL_CONFIG__SPAD_ENABLES_REF_0 = 0x000D
REF_SPAD_MAN__NUM_REQUESTED_REF_SPADS = 0x0014
ALGO__PART_TO_PART_RANGE_OFFSET_MM = 0x001E  # s13 in 11.2 fixed point mm, added to every range
MM_CONFIG__INNER_OFFSET_MM = 0x0020
MM_CONFIG__OUTER_OFFSET_MM = 0x0022
TEST_MODE__CTRL = 0x0027
GPIO_HV_MUX__CTRL = 0x0030  # bit4 = 1: interrupt active low
GPIO__TIO_HV_STATUS = 0x0031  # bit0 = the interrupt line's level
SYSTEM__INTERRUPT_CONFIG_GPIO = 0x0046
PHASECAL_CONFIG__TIMEOUT_MACROP = 0x004B
RANGE_CONFIG__TIMEOUT_MACROP_A_HI = 0x005E
RANGE_CONFIG__VCSEL_PERIOD_A = 0x0060
RANGE_CONFIG__TIMEOUT_MACROP_B_HI = 0x0061
RANGE_CONFIG__VCSEL_PERIOD_B = 0x0063
RANGE_CONFIG__SIGMA_THRESH = 0x0064  # u16, mm in 14.2
RANGE_CONFIG__MIN_COUNT_RATE_RTN_LIMIT_MCPS = 0x0066  # u16, MCPS in 9.7
SYSTEM__INTERMEASUREMENT_PERIOD = 0x006C  # u32, slow-oscillator ticks
SYSTEM__THRESH_HIGH = 0x0072
SYSTEM__THRESH_LOW = 0x0074
ROI_CONFIG__USER_ROI_CENTRE_SPAD = 0x007F
ROI_CONFIG__USER_ROI_REQUESTED_GLOBAL_XY_SIZE = 0x0080  # (height - 1) << 4 | (width - 1), in SPADs (ULD SetROI)
SYSTEM__INTERRUPT_CLEAR = 0x0086
SYSTEM__MODE_START = 0x0087
RESULT__INTERRUPT_STATUS = 0x0088
RESULT__RANGE_STATUS = 0x0089
RESULT__STREAM_COUNT = 0x008B
RESULT__DSS_ACTUAL_EFFECTIVE_SPADS_SD0 = 0x008C  # u16, 8.8
RESULT__PEAK_SIGNAL_COUNT_RATE_MCPS_SD0 = 0x008E  # u16, 9.7
RESULT__AMBIENT_COUNT_RATE_MCPS_SD0 = 0x0090  # u16, 9.7
RESULT__SIGMA_SD0 = 0x0092  # u16, mm in 14.2
RESULT__FINAL_CROSSTALK_CORRECTED_RANGE_MM_SD0 = 0x0096
RESULT__PEAK_SIGNAL_COUNT_RATE_CROSSTALK_CORRECTED_MCPS_SD0 = 0x0098
RESULT__SPARE_0_SD1 = 0x00AC  # the full API reads the reference-SPAD map here after its test
REF_SPAD_CHAR_RESULT__NUM_ACTUAL_REF_SPADS = 0x00D9
REF_SPAD_CHAR_RESULT__REF_LOCATION = 0x00DA
RESULT__OSC_CALIBRATE_VAL = 0x00DE
FIRMWARE__SYSTEM_STATUS = 0x00E5
IDENTIFICATION__MODEL_ID = 0x010F

# Host writes to these indexes are ignored: results, firmware status and identification belong to the part.
READ_ONLY = range(0x0088, 0x0114)

MODE_SINGLE_SHOT = 0x10
MODE_BACK_TO_BACK = 0x20
MODE_TIMED = 0x40
MODE_ABORT = 0x80

# Raw device range status (RESULT__RANGE_STATUS bits 4:0), as the full API's VL53L1_DEVICEERROR_* name them.
MSRCNOTARGET = 4  # no target: ULD status 2, signal fail
SIGMATHRESHOLDCHECK = 6  # ULD 1, sigma fail
MINCLIP = 8  # ULD 3, below the minimum range
RANGECOMPLETE = 9  # ULD 0, valid

NO_TARGET_RANGE_MM = 8191  # what the part reports in the range register with no target

# The part's state after its firmware boot (index -> byte); every index not listed reads 0x00.
# 0x0001..0x0024 are loaded from the part's NVM; values here are those of a typical calibrated part.
# 0x002D..0x0087 are the tuned defaults that ST's ULD writes as its 91-byte default configuration; the
# power-on register contents are not published, so the emulation boots with them, with one exception:
# GPIO_HV_MUX__CTRL boots as 0x11 (active-low interrupt). The reference notes say 0x01, but drivers that never
# write that register (Pololu's VL53L1X library and its ports) test data ready as GPIO__TIO_HV_STATUS
# bit0 == 0, which is right on the real part only if bit4 is set at power-on; the ULD's block then writes
# 0x01 (active high), and both kinds of driver work as they do on the part.
_NVM = {
    0x0001: 0x29,  # I2C_SLAVE__DEVICE_ADDRESS
    0x0002: 0x0B, 0x0003: 0x06, 0x0004: 0x0A, 0x0005: 0x2B,  # analog trims
    0x0006: 0xBC, 0x0007: 0xCC,  # OSC_MEASURED__FAST_OSC__FREQUENCY (11.8 MHz, the full API's nominal)
    0x0008: 0x81, 0x0009: 0x80, 0x000A: 0x07,  # VHV_CONFIG__*
    0x000D: 0xFF, 0x000E: 0xFF, 0x000F: 0xFF, 0x0010: 0xFF, 0x0011: 0xFF, 0x0012: 0x0F,  # ref SPAD map
    0x0014: 0x0E, 0x0015: 0x01,  # REF_SPAD_MAN__NUM_REQUESTED_REF_SPADS, _REF_LOCATION
    0x001C: 0x0A, 0x001D: 0x00,  # REF_SPAD_CHAR__TOTAL_RATE_TARGET_MCPS
    0x0024: 0x0A, 0x0025: 0x00,  # DSS_CONFIG__TARGET_TOTAL_RATE_MCPS
}  # fmt: skip
_STATIC_DEFAULTS = bytes.fromhex(
    "00 00 00 11 02 00 02 08"  # 0x2D..0x34 (0x30 = 0x11, see above)
    "00 08 10 01 01 00 00 00"  # 0x35..0x3C
    "00 ff 00 0f 00 00 00 00"  # 0x3D..0x44
    "00 20 0b 00 00 02 0a 21"  # 0x45..0x4C
    "00 00 05 00 00 00 00 c8"  # 0x4D..0x54
    "00 00 38 ff 01 00 08 00"  # 0x55..0x5C
    # 0x5D..0x64: long mode; timeout words A 0x01CC, B 0x01F1, as in ST's ULD default configuration block. ST's
    # GetTimingBudgetInMs reads A alone, and 0x01CC is its long-mode 100 ms: the part's default is 100 ms. Not a
    # ULD table pair, so timing_budget_s decodes it as phase A + B + guard, 85.7 ms: kept so, as the onboard
    # driver's SensorInit ranges once at this default and the committed LiDAR flights depend on its length
    # (docs/devices.md, known divergences).
    "00 01 cc 0f 01 f1 0d 01"
    "68 00 80 08 b8 00 00 00"  # 0x65..0x6C
    "00 0f 89 00 00 00 00 00"  # 0x6D..0x74: inter-measurement 0x00000F89, 100 ms (see RESULT__OSC_CALIBRATE_VAL)
    "00 00 01 0f 0d 0e 0e 00"  # 0x75..0x7C
    "00 02 c7 ff 9b 00 00 00"  # 0x7D..0x84: full 16x16 ROI
    "01 00 00"  # 0x85..0x87
)
assert len(_STATIC_DEFAULTS) == 0x88 - 0x2D, len(_STATIC_DEFAULTS)
_IDENTIFICATION_AND_STATUS = {
    RESULT__OSC_CALIBRATE_VAL: 0x00,
    RESULT__OSC_CALIBRATE_VAL + 1: 0x25,  # 37 ticks per ms: 0x0F89 = 100 ms x 37 x 1.075 (the ULD's scaling)
    FIRMWARE__SYSTEM_STATUS: 0x01,
    0x010F: 0xEA, 0x0110: 0xCC, 0x0111: 0x10,  # IDENTIFICATION__MODEL_ID, MODULE_TYPE, REVISION_ID
    0x0112: 0x00, 0x0113: 0x01,  # IDENTIFICATION__MODULE_ID
    0x013E: 0x00, 0x013F: 0xFF,  # ROI_CONFIG__MODE_ROI_CENTRE_SPAD, _XY_SIZE (the full API's DataInit reads them)
}  # fmt: skip


def power_on_image() -> bytearray:
    """The 64 KiB register space as the firmware leaves it after boot."""
    regs = bytearray(0x10000)
    for index, value in (_NVM | _IDENTIFICATION_AND_STATUS).items():
        regs[index] = value
    regs[0x2D:0x88] = _STATIC_DEFAULTS
    return regs


# ULD timing-budget words (RANGE_CONFIG__TIMEOUT_MACROP_A_HI, _B_HI) -> budget in ms, per distance mode.
ULD_BUDGETS_MS = {
    "short": {(0x001D, 0x0027): 15, (0x0051, 0x006E): 20, (0x00D6, 0x006E): 33, (0x01AE, 0x01E8): 50,
              (0x02E1, 0x0388): 100, (0x03E1, 0x0496): 200, (0x0591, 0x05C1): 500},
    # (0x01CC, 0x01F1): the power-on default block's words, which ST's VL53L1X_GetTimingBudgetInMs reads (by
    # its A word) as 100 ms: the real part's default ranging, where the macro-period decode gives 85.7 ms.
    "long": {(0x001E, 0x0022): 20, (0x0060, 0x006E): 33, (0x00AD, 0x00C6): 50, (0x01CC, 0x01EA): 100,
             (0x01CC, 0x01F1): 100, (0x02D9, 0x02F8): 200, (0x048F, 0x04A4): 500},
}  # fmt: skip
ROI_MIN_SPADS, ROI_MAX_SPADS = 4, 16  # the datasheet's programmable ROI, 4x4 to 16x16 SPADs


def roi_size(regs: bytearray) -> tuple[int, int]:
    """The receiving ROI's (width, height) in SPADs, clamped to the part's 4..16."""
    xy = regs[ROI_CONFIG__USER_ROI_REQUESTED_GLOBAL_XY_SIZE]
    return tuple(min(max(v + 1, ROI_MIN_SPADS), ROI_MAX_SPADS) for v in (xy & 0x0F, xy >> 4))


TIMING_GUARD_US = 4528  # the full API's fixed overhead of one ranging, beyond its A and B phases


def decode_timeout_mclks(word: int) -> int:
    """A timeout register (LSB << MSB) + 1, in macro periods."""
    return ((word & 0xFF) << (word >> 8)) + 1


def macro_period_us(vcsel_period_reg: int, fast_osc_reg: int) -> float:
    """One macro period: 2304 VCSEL periods of (reg + 1) * 2 PLL clocks, the PLL at 64x the fast oscillator."""
    pll_period_us = 4096.0 / (64.0 * max(fast_osc_reg, 1))
    return 2304 * (vcsel_period_reg + 1) * 2 * pll_period_us


def distance_mode(vcsel_period_a: int) -> str:
    """Short (0x07), medium (0x0B, full API) or long (0x0F) mode, from RANGE_CONFIG__VCSEL_PERIOD_A."""
    if vcsel_period_a <= 0x07:
        return "short"
    return "medium" if vcsel_period_a <= 0x0B else "long"


def timing_budget_s(regs: bytearray) -> float:
    """How long one ranging takes with the configuration in `regs`.

    The ULD's table words give its budgets exactly; any other words (Pololu's and the full API's, which
    compute them from the fast oscillator) give phase A plus phase B plus the fixed guard.
    """
    a = regs[RANGE_CONFIG__TIMEOUT_MACROP_A_HI] << 8 | regs[RANGE_CONFIG__TIMEOUT_MACROP_A_HI + 1]
    b = regs[RANGE_CONFIG__TIMEOUT_MACROP_B_HI] << 8 | regs[RANGE_CONFIG__TIMEOUT_MACROP_B_HI + 1]
    mode = distance_mode(regs[RANGE_CONFIG__VCSEL_PERIOD_A])
    ms = ULD_BUDGETS_MS.get(mode, {}).get((a, b))
    if ms is not None:
        return ms / 1000.0
    osc = regs[OSC_MEASURED__FAST_OSC__FREQUENCY] << 8 | regs[OSC_MEASURED__FAST_OSC__FREQUENCY + 1]
    us = (
        decode_timeout_mclks(a) * macro_period_us(regs[RANGE_CONFIG__VCSEL_PERIOD_A], osc)
        + decode_timeout_mclks(b) * macro_period_us(regs[RANGE_CONFIG__VCSEL_PERIOD_B], osc)
        + TIMING_GUARD_US
    )
    return us / 1e6


def u16(regs: bytearray, index: int) -> int:
    return regs[index] << 8 | regs[index + 1]


def u32(regs: bytearray, index: int) -> int:
    return int.from_bytes(regs[index : index + 4], "big")


def put_u16(regs: bytearray, index: int, value: int) -> None:
    regs[index : index + 2] = (int(value) & 0xFFFF).to_bytes(2, "big")
