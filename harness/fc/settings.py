"""The FC's stored configuration as Betaflight 3.5.7 keeps it: CLI settings (interface/settings.c names, types,
ranges and lookup tables), features, the RC map, mode ranges, serial ports and the rest MSP reads and writes.

`Settings` is the live copy that MSP set commands and the CLI change; `to_fc_config` turns it into the FcConfig
the FC boots with. Defaults are 3.5.7's for the CLRACINGF7 target (pgResetFn_* / PG_RESET_TEMPLATE of each
group); `from_fc_config` lays a drone's FcConfig over them, so `diff` shows what the paper drone changed.

The eeprom file is JSON, not 3.5.7's binary parameter-group image: nothing outside the harness reads it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from harness.fc.config import MAX_MODE_ACTIVATION_CONDITION_COUNT, FcConfig, ModeRange

MASTER, PROFILE, RATES = "master", "profile", "rates"
EEPROM_FORMAT = "flyhil-fc-eeprom"
EEPROM_VERSION = 1

OFF_ON = ("OFF", "ON")
ALIGNMENT = ("DEFAULT", "CW0", "CW90", "CW180", "CW270", "CW0FLIP", "CW90FLIP", "CW180FLIP", "CW270FLIP")
LOWPASS = ("PT1", "BIQUAD")
# lookupTablePwmProtocol: standard PWM is "OFF" in 3.5's CLI; FcConfig calls it "PWM".
PWM_PROTOCOL = ("OFF", "ONESHOT125", "ONESHOT42", "MULTISHOT", "BRUSHED", "DSHOT150", "DSHOT300", "DSHOT600",
                "DSHOT1200", "PROSHOT1000")  # fmt: skip
ACC_HARDWARE = ("AUTO", "NONE", "ADXL345", "MPU6050", "MMA8452", "BMA280", "LSM303DLHC", "MPU6000", "MPU6500",
                "MPU9250", "ICM20601", "ICM20602", "ICM20608G", "ICM20649", "ICM20689", "BMI160", "FAKE")  # fmt: skip
BARO_HARDWARE = ("AUTO", "NONE", "BMP085", "MS5611", "BMP280", "LPS", "QMP6988")
MAG_HARDWARE = ("AUTO", "NONE", "HMC5883", "AK8975", "AK8963", "QMC5883")
SERIAL_RX = ("SPEK1024", "SPEK2048", "SBUS", "SUMD", "SUMH", "XB-B", "XB-B-RJ01", "IBUS", "JETIEXBUS", "CRSF",
             "SRXL", "CUSTOM", "FPORT")  # fmt: skip
CURRENT_METER = ("NONE", "ADC", "VIRTUAL", "ESC", "MSP")
VOLTAGE_METER = ("NONE", "ADC", "ESC")

# Feature bits (config/feature.h) and cli.c's featureNames ("" = unused bit).
FEATURE_NAMES = ("RX_PPM", "", "INFLIGHT_ACC_CAL", "RX_SERIAL", "MOTOR_STOP", "SERVO_TILT", "SOFTSERIAL", "GPS",
                 "", "RANGEFINDER", "TELEMETRY", "", "3D", "RX_PARALLEL_PWM", "RX_MSP", "RSSI_ADC", "LED_STRIP",
                 "DISPLAY", "OSD", "", "CHANNEL_FORWARDING", "TRANSPONDER", "AIRMODE", "", "", "RX_SPI", "SOFTSPI",
                 "ESC_SENSOR", "ANTI_GRAVITY", "DYNAMIC_FILTER")  # fmt: skip
FEATURE_RX_SERIAL, FEATURE_RX_MSP, FEATURE_AIRMODE = 1 << 3, 1 << 14, 1 << 22
FEATURE_ESC_SENSOR, FEATURE_ANTI_GRAVITY, FEATURE_DYNAMIC_FILTER = 1 << 27, 1 << 28, 1 << 29
FEATURE_GPS, FEATURE_3D, FEATURE_LED_STRIP, FEATURE_TELEMETRY = 1 << 7, 1 << 12, 1 << 16, 1 << 10
# feature.c: DEFAULT_FEATURES (0) | DEFAULT_RX_FEATURE (RX_SERIAL on this target) | DYNAMIC_FILTER | ANTI_GRAVITY.
DEFAULT_FEATURES = FEATURE_RX_SERIAL | FEATURE_DYNAMIC_FILTER | FEATURE_ANTI_GRAVITY
DEFAULT_RCMAP = "AETR1234"

# Serial ports this target has (serialPortIdentifier_e): VCP 20, UART1..6 0..5. UART1 carries MSP
# (FUNCTION_MSP = 1) in 3.5's serial defaults; baud index 5 = 115200.
SERIAL_PORT_IDS = (20, 0, 1, 2, 3, 4, 5)
FUNCTION_MSP = 1
BAUD_RATES = (0, 9600, 19200, 38400, 57600, 115200, 230400, 250000, 400000, 460800, 500000, 921600, 1000000,
              1500000, 2000000, 2470000)  # fmt: skip
RXFAIL_AUTO, RXFAIL_HOLD, RXFAIL_SET = 0, 1, 2


@dataclass(frozen=True)
class Setting:
    """One CLI variable: a number in [lo, hi], a name from `table`, or an array of `length` numbers."""

    name: str
    section: str
    default: int | tuple[int, ...]
    lo: int = 0
    hi: int = 255
    table: tuple[str, ...] | None = None
    length: int = 0  # > 0: an array (MODE_ARRAY)

    def format(self, value: int | tuple[int, ...]) -> str:
        if self.length:
            return ",".join(str(v) for v in value)  # type: ignore[union-attr]
        if self.table is not None:
            return self.table[value]  # type: ignore[index]
        return str(value)

    def parse(self, text: str) -> int | tuple[int, ...] | None:
        """cliSet's reading of a value: None where 3.5.7 answers 'Invalid value'."""
        text = text.strip()
        if self.length:
            # atoi of each comma-separated item; missing items keep 0 (3.5.7 writes only those given).
            parts = [p.strip() for p in text.split(",")][: self.length]
            vals = [_atoi(p) for p in parts] + [0] * (self.length - len(parts))
            lo, hi = (-32768, 32767) if self.lo < 0 else (0, 65535)
            return tuple(min(max(v, lo), hi) for v in vals)
        if self.table is not None:
            upper = [t.upper() for t in self.table]
            return upper.index(text.upper()) if text.upper() in upper else None
        v = _atoi(text)
        return v if self.lo <= v <= self.hi else None


def _atoi(text: str) -> int:
    """C atoi: leading sign and digits, anything after ignored, 0 when none."""
    i, n = 0, len(text)
    while i < n and text[i] == " ":
        i += 1
    j = i + 1 if i < n and text[i] in "+-" else i
    k = j
    while k < n and text[k].isdigit():
        k += 1
    return int(text[i:k]) if k > j else 0


def _s(name, section, default, lo=0, hi=255, table=None, length=0) -> Setting:
    return Setting(name, section, default, lo, hi, table, length)


M, P, R = MASTER, PROFILE, RATES
# In valueTable order (settings.c), the subset this emulation keeps.
SETTINGS: tuple[Setting, ...] = (
    _s("align_gyro", M, 0, table=ALIGNMENT),
    _s("gyro_hardware_lpf", M, 0, table=("NORMAL", "EXPERIMENTAL", "1KHZ_SAMPLING")),
    _s("gyro_32khz_hardware_lpf", M, 0, table=("NORMAL", "EXPERIMENTAL")),
    _s("gyro_sync_denom", M, 1, 1, 32),
    _s("gyro_lowpass_type", M, 0, table=LOWPASS),
    _s("gyro_lowpass_hz", M, 100, 0, 16000),
    _s("gyro_lowpass2_type", M, 0, table=LOWPASS),
    _s("gyro_lowpass2_hz", M, 300, 0, 16000),
    _s("gyro_notch1_hz", M, 0, 0, 16000),
    _s("gyro_notch1_cutoff", M, 0, 0, 16000),
    _s("gyro_notch2_hz", M, 0, 0, 16000),
    _s("gyro_notch2_cutoff", M, 0, 0, 16000),
    _s("gyro_calib_duration", M, 125, 50, 3000),
    _s("gyro_calib_noise_limit", M, 48, 0, 200),
    _s("gyro_offset_yaw", M, 0, -1000, 1000),
    _s("gyro_overflow_detect", M, 2, table=("OFF", "YAW", "ALL")),
    _s("align_acc", M, 0, table=ALIGNMENT),
    _s("acc_hardware", M, 0, table=ACC_HARDWARE),
    _s("acc_lpf_hz", M, 10, 0, 400),
    _s("acc_trim_pitch", M, 0, -300, 300),
    _s("acc_trim_roll", M, 0, -300, 300),
    _s("acc_calibration", M, (0, 0, 0), -32768, 32767, length=3),
    _s("align_mag", M, 0, table=ALIGNMENT),
    _s("mag_hardware", M, 0, table=MAG_HARDWARE),
    _s("mag_declination", M, 0, -18000, 18000),
    _s("baro_hardware", M, 0, table=BARO_HARDWARE),
    _s("mid_rc", M, 1500, 1200, 1700),
    _s("min_check", M, 1050, 750, 2250),
    _s("max_check", M, 1900, 750, 2250),
    _s("rssi_channel", M, 0, 0, 18),
    _s("rc_interp", M, 2, table=("OFF", "PRESET", "AUTO", "MANUAL")),
    _s("rc_interp_ch", M, 2, table=("RP", "RPY", "RPYT", "T", "RPT")),
    _s("rc_interp_int", M, 19, 1, 50),
    _s("rc_smoothing_type", M, 0, table=("INTERPOLATION", "FILTER")),
    _s("rc_smoothing_input_hz", M, 0, 0, 255),
    _s("rc_smoothing_derivative_hz", M, 0, 0, 255),
    _s("rc_smoothing_input_type", M, 1, table=("PT1", "BIQUAD")),
    _s("rc_smoothing_derivative_type", M, 2, table=("OFF", "PT1", "BIQUAD")),
    _s("fpv_mix_degrees", M, 0, 0, 50),
    _s("serialrx_provider", M, 0, table=SERIAL_RX),
    _s("spektrum_sat_bind", M, 0, 0, 10),
    _s("airmode_start_throttle_percent", M, 32, 0, 100),
    _s("rx_min_usec", M, 885, 750, 2250),
    _s("rx_max_usec", M, 2115, 750, 2250),
    _s("blackbox_p_ratio", M, 32, 0, 32767),
    _s("blackbox_device", M, 1, table=("NONE", "SPIFLASH", "SDCARD", "SERIAL")),
    _s("blackbox_record_acc", M, 1, table=OFF_ON),
    _s("blackbox_mode", M, 0, table=("NORMAL", "MOTOR_TEST", "ALWAYS")),
    _s("min_throttle", M, 1070, 750, 2250),
    _s("max_throttle", M, 2000, 750, 2250),
    _s("min_command", M, 1000, 750, 2250),
    _s("dshot_idle_value", M, 450, 0, 2000),
    _s("use_unsynced_pwm", M, 0, table=OFF_ON),
    _s("motor_pwm_protocol", M, 1, table=PWM_PROTOCOL),
    _s("motor_pwm_rate", M, 480, 200, 32000),
    _s("motor_pwm_inversion", M, 0, table=OFF_ON),
    _s("failsafe_delay", M, 4, 0, 200),
    _s("failsafe_off_delay", M, 10, 0, 200),
    _s("failsafe_throttle", M, 1000, 750, 2250),
    _s("failsafe_switch_mode", M, 0, table=("STAGE1", "KILL", "STAGE2")),
    _s("failsafe_throttle_low_delay", M, 100, 0, 300),
    _s("failsafe_procedure", M, 1, table=("AUTO-LAND", "DROP", "GPS-RESCUE")),
    _s("align_board_roll", M, 0, -180, 360),
    _s("align_board_pitch", M, 0, -180, 360),
    _s("align_board_yaw", M, 0, -180, 360),
    _s("bat_capacity", M, 0, 0, 20000),
    _s("vbat_max_cell_voltage", M, 43, 10, 50),
    _s("vbat_full_cell_voltage", M, 41, 10, 50),
    _s("vbat_min_cell_voltage", M, 33, 10, 50),
    _s("vbat_warning_cell_voltage", M, 35, 10, 50),
    _s("vbat_hysteresis", M, 1, 0, 250),
    _s("current_meter", M, 1, table=CURRENT_METER),
    _s("battery_meter", M, 1, table=VOLTAGE_METER),
    _s("vbat_detect_cell_voltage", M, 30, 0, 200),
    _s("use_vbat_alerts", M, 1, table=OFF_ON),
    _s("vbat_scale", M, 110, 0, 255),
    _s("vbat_divider", M, 10, 1, 255),
    _s("vbat_multiplier", M, 1, 1, 255),
    _s("ibata_scale", M, 250, -16000, 16000),
    _s("ibata_offset", M, 0, -32000, 32000),
    _s("ibatv_scale", M, 0, -16000, 16000),
    _s("ibatv_offset", M, 0, 0, 16000),
    _s("3d_deadband_low", M, 1406, 750, 1500),
    _s("3d_deadband_high", M, 1514, 1500, 2250),
    _s("3d_neutral", M, 1460, 750, 2250),
    _s("3d_deadband_throttle", M, 50, 1, 100),
    _s("serial_update_rate_hz", M, 100, 100, 2000),
    _s("small_angle", M, 25, 0, 180),
    _s("auto_disarm_delay", M, 5, 0, 60),
    _s("deadband", M, 0, 0, 32),
    _s("yaw_deadband", M, 0, 0, 100),
    _s("yaw_motors_reversed", M, 0, table=OFF_ON),
    _s("pid_process_denom", M, 4, 1, 16),
    _s("vcd_video_system", M, 0, table=("AUTO", "PAL", "NTSC")),
    _s("osd_units", M, 1, table=("IMPERIAL", "METRIC")),
    _s("osd_rssi_alarm", M, 20, 0, 100),
    _s("osd_cap_alarm", M, 2200, 0, 20000),
    _s("osd_alt_alarm", M, 100, 0, 10000),
    _s("pwr_on_arm_grace", M, 5, 0, 30),
    _s("usb_hid_cdc", M, 0, table=OFF_ON),
    _s("dterm_lowpass_type", P, 0, table=LOWPASS),
    _s("dterm_lowpass_hz", P, 100, 0, 16000),
    _s("dterm_lowpass2_hz", P, 200, 0, 16000),
    _s("dterm_notch_hz", P, 0, 0, 16000),
    _s("dterm_notch_cutoff", P, 0, 0, 16000),
    _s("vbat_pid_gain", P, 0, table=OFF_ON),
    _s("pid_at_min_throttle", P, 1, table=OFF_ON),
    _s("anti_gravity_mode", P, 0, table=("SMOOTH", "STEP")),
    _s("anti_gravity_threshold", P, 250, 20, 1000),
    _s("anti_gravity_gain", P, 5000, 1000, 30000),
    _s("feedforward_transition", P, 0, 0, 100),
    _s("acc_limit_yaw", P, 100, 0, 500),
    _s("acc_limit", P, 0, 0, 500),
    _s("iterm_rotation", P, 1, table=OFF_ON),
    _s("smart_feedforward", P, 0, table=OFF_ON),
    _s("iterm_relax", P, 0, table=("OFF", "RP", "RPY", "RP_INC", "RPY_INC")),
    _s("iterm_relax_type", P, 0, table=("GYRO", "SETPOINT")),
    _s("iterm_windup", P, 40, 30, 99),
    _s("iterm_limit", P, 150, 0, 500),
    _s("pidsum_limit", P, 500, 100, 1000),
    _s("pidsum_limit_yaw", P, 400, 100, 1000),
    _s("yaw_lowpass_hz", P, 0, 0, 500),
    _s("throttle_boost", P, 5, 0, 100),
    _s("acro_trainer_angle_limit", P, 20, 10, 80),
    _s("p_pitch", P, 50, 0, 200),
    _s("i_pitch", P, 50, 0, 200),
    _s("d_pitch", P, 27, 0, 200),
    _s("f_pitch", P, 60, 0, 2000),
    _s("p_roll", P, 46, 0, 200),
    _s("i_roll", P, 45, 0, 200),
    _s("d_roll", P, 25, 0, 200),
    _s("f_roll", P, 60, 0, 2000),
    _s("p_yaw", P, 65, 0, 200),
    _s("i_yaw", P, 45, 0, 200),
    _s("d_yaw", P, 0, 0, 200),
    _s("f_yaw", P, 60, 0, 2000),
    _s("p_level", P, 50, 0, 200),
    _s("i_level", P, 50, 0, 200),
    _s("d_level", P, 75, 0, 200),
    _s("level_limit", P, 55, 10, 90),
    _s("abs_control_gain", P, 0, 0, 20),
    _s("thr_mid", R, 50, 0, 100),
    _s("thr_expo", R, 0, 0, 100),
    _s("roll_rc_rate", R, 100, 0, 255),
    _s("pitch_rc_rate", R, 100, 0, 255),
    _s("yaw_rc_rate", R, 100, 0, 255),
    _s("roll_expo", R, 0, 0, 100),
    _s("pitch_expo", R, 0, 0, 100),
    _s("yaw_expo", R, 0, 0, 100),
    _s("roll_srate", R, 70, 0, 100),
    _s("pitch_srate", R, 70, 0, 100),
    _s("yaw_srate", R, 70, 0, 100),
    _s("tpa_rate", R, 10, 0, 100),
    _s("tpa_breakpoint", R, 1650, 750, 2250),
    _s("throttle_limit_type", R, 0, table=("OFF", "SCALE", "CLIP")),
    _s("throttle_limit_percent", R, 100, 25, 100),
)
BY_NAME = {s.name: s for s in SETTINGS}

# Values MSP carries that have no CLI variable here (name: 3.5.7 default).
EXTRA_DEFAULTS = {
    "alt_hold_deadband": 40,  # rcControlsConfig
    "beeper_off_flags": 0,
    "dshot_beacon_tone": 1,
    "dshot_beacon_off_flags": 0x202,  # DSHOT_BEACON_ALLOWED_MODES: RX_LOST | RX_SET
    "gyro_use_32khz": 0,
    "gyro_to_use": 0,
    "gyro_high_fsr": 0,
    "mixer_mode": 3,  # MIXER_QUADX
    "p_mag": 40,
    "i_mag": 0,
    "d_mag": 0,
    "rx_spi_protocol": 0,
    "rx_spi_id": 0,
    "rx_spi_rf_channel_count": 0,
    "osd_enabled_warnings": 0xFFFF,
    "gps_provider": 0,
    "gps_sbas_mode": 0,
    "gps_auto_config": 1,
    "gps_auto_baud": 0,
}


def _default_serial_ports() -> list[list[int]]:
    # identifier, functionMask, msp, gps, telemetry, blackbox baud index (io/serial.c pgResetFn_serialConfig)
    return [[pid, FUNCTION_MSP if pid in (20, 0) else 0, 5, 4, 0, 6] for pid in SERIAL_PORT_IDS]


def _default_rxfail() -> list[list[int]]:
    # rx_failsafe: mode AUTO for the sticks, HOLD for AUX; step for 1500 us ((1500 - 750) / 25 = 30).
    return [[RXFAIL_AUTO if ch < 4 else RXFAIL_HOLD, 30] for ch in range(18)]


@dataclass
class Settings:
    values: dict[str, int | tuple[int, ...]] = field(default_factory=lambda: {s.name: s.default for s in SETTINGS})
    extra: dict[str, int] = field(default_factory=lambda: dict(EXTRA_DEFAULTS))
    features: int = DEFAULT_FEATURES
    rcmap: str = DEFAULT_RCMAP
    name: str = ""
    mode_ranges: list[ModeRange | None] = field(default_factory=lambda: [None] * MAX_MODE_ACTIVATION_CONDITION_COUNT)
    adjustment_ranges: list[list[int]] = field(default_factory=lambda: [[0] * 6 for _ in range(15)])
    serial_ports: list[list[int]] = field(default_factory=_default_serial_ports)
    rxfail: list[list[int]] = field(default_factory=_default_rxfail)

    def __getitem__(self, name: str):
        return self.values[name] if name in self.values else self.extra[name]

    def __setitem__(self, name: str, value) -> None:
        if name in self.values:
            self.values[name] = value
        else:
            self.extra[name] = value

    def copy(self) -> Settings:
        return Settings.from_json(self.to_json())

    # -- FcConfig both ways --------------------------------------------------------------------------
    @classmethod
    def from_fc_config(cls, c: FcConfig) -> Settings:
        s = cls()
        v = s.values
        for axis, pid in (("roll", c.pid_roll), ("pitch", c.pid_pitch), ("yaw", c.pid_yaw)):
            for term, x in zip("pidf", pid, strict=True):
                v[f"{term}_{axis}"] = x
        v["p_level"], v["i_level"], v["d_level"] = c.pid_level
        s.extra["p_mag"], s.extra["i_mag"], s.extra["d_mag"] = c.pid_mag
        for axis, r, e, sr in zip(("roll", "pitch", "yaw"), c.rc_rates, c.rc_expo, c.rates, strict=True):
            v[f"{axis}_rc_rate"], v[f"{axis}_expo"], v[f"{axis}_srate"] = r, e, sr
        for key, attr in _DIRECT.items():
            v[key] = getattr(c, attr)
        v["throttle_limit_type"] = BY_NAME["throttle_limit_type"].table.index(c.throttle_limit_type)
        proto = "OFF" if c.motor_pwm_protocol == "PWM" else c.motor_pwm_protocol
        v["motor_pwm_protocol"] = PWM_PROTOCOL.index(proto)
        v["acc_calibration"] = tuple(c.acc_calibration) if c.acc_calibration is not None else (0, 0, 0)
        v["acc_trim_pitch"], v["acc_trim_roll"] = c.acc_trim
        # The drone takes RC over MSP: RX_MSP instead of the target's RX_SERIAL.
        s.features = (s.features & ~FEATURE_RX_SERIAL) | FEATURE_RX_MSP
        if c.airmode:
            s.features |= FEATURE_AIRMODE
        s.rcmap = c.rcmap
        s.name = c.name
        s.mode_ranges = list(c.mode_ranges) + [None] * (MAX_MODE_ACTIVATION_CONDITION_COUNT - len(c.mode_ranges))
        baud = BAUD_RATES.index(c.baudrate) if c.baudrate in BAUD_RATES else 5
        for port in s.serial_ports:
            if port[0] == 0:
                port[2] = baud
        return s

    def to_fc_config(self, base: FcConfig) -> FcConfig:
        """`base` with every field this store holds replaced; raises ValueError where FcConfig refuses one."""
        v = self.values
        kw: dict[str, object] = {}
        for axis in ("roll", "pitch", "yaw"):
            kw[f"pid_{axis}"] = tuple(v[f"{t}_{axis}"] for t in "pidf")
        kw["pid_level"] = (v["p_level"], v["i_level"], v["d_level"])
        kw["pid_mag"] = (self.extra["p_mag"], self.extra["i_mag"], self.extra["d_mag"])
        kw["rc_rates"] = tuple(v[f"{a}_rc_rate"] for a in ("roll", "pitch", "yaw"))
        kw["rc_expo"] = tuple(v[f"{a}_expo"] for a in ("roll", "pitch", "yaw"))
        kw["rates"] = tuple(v[f"{a}_srate"] for a in ("roll", "pitch", "yaw"))
        for key, attr in _DIRECT.items():
            kw[attr] = v[key]
        kw["throttle_limit_type"] = BY_NAME["throttle_limit_type"].table[v["throttle_limit_type"]]
        proto = PWM_PROTOCOL[v["motor_pwm_protocol"]]
        proto = "PWM" if proto == "OFF" else proto
        if proto not in ("PWM", "ONESHOT125", "ONESHOT42", "MULTISHOT", "DSHOT150", "DSHOT300", "DSHOT600"):
            proto = base.motor_pwm_protocol  # BRUSHED, DSHOT1200, PROSHOT1000: not emulated
        kw["motor_pwm_protocol"] = proto
        cal = tuple(v["acc_calibration"])
        kw["acc_calibration"] = None if cal == (0, 0, 0) else cal
        kw["acc_trim"] = (v["acc_trim_pitch"], v["acc_trim_roll"])
        kw["airmode"] = bool(self.features & FEATURE_AIRMODE)
        kw["rcmap"] = self.rcmap
        kw["name"] = self.name
        kw["mode_ranges"] = tuple(m for m in self.mode_ranges if m is not None)
        port = next(p for p in self.serial_ports if p[0] == 0)
        kw["baudrate"] = BAUD_RATES[port[2]] if 0 < port[2] < len(BAUD_RATES) else base.baudrate
        return dataclasses.replace(base, **kw)

    # -- the eeprom file -----------------------------------------------------------------------------
    def to_json(self) -> str:
        return json.dumps({
            "format": EEPROM_FORMAT, "version": EEPROM_VERSION, "firmware": "Betaflight 3.5.7",
            "settings": {k: list(x) if isinstance(x, tuple) else x for k, x in self.values.items()},
            "extra": self.extra, "features": self.features, "rcmap": self.rcmap, "name": self.name,
            "aux": [None if m is None else dataclasses.astuple(m) for m in self.mode_ranges],
            "adjrange": self.adjustment_ranges, "serial": self.serial_ports, "rxfail": self.rxfail,
        }, indent=1)  # fmt: skip

    @classmethod
    def from_json(cls, text: str) -> Settings:
        raw = json.loads(text)
        if not isinstance(raw, dict) or raw.get("format") != EEPROM_FORMAT:
            raise ValueError(f"not a flyhil FC eeprom (format {EEPROM_FORMAT!r} expected)")
        if raw.get("version") != EEPROM_VERSION:
            raise ValueError(f"eeprom version {raw.get('version')!r}, expected {EEPROM_VERSION}")
        s = cls()
        for k, x in raw.get("settings", {}).items():
            if k not in BY_NAME:
                raise ValueError(f"unknown setting {k!r}")
            s.values[k] = tuple(x) if BY_NAME[k].length else int(x)
        s.extra.update({k: int(x) for k, x in raw.get("extra", {}).items()})
        s.features = int(raw.get("features", s.features))
        s.rcmap = str(raw.get("rcmap", s.rcmap))
        s.name = str(raw.get("name", s.name))
        aux = raw.get("aux", [None] * MAX_MODE_ACTIVATION_CONDITION_COUNT)
        s.mode_ranges = [None if m is None else ModeRange(*m) for m in aux]
        s.adjustment_ranges = raw.get("adjrange", s.adjustment_ranges)
        s.serial_ports = raw.get("serial", s.serial_ports)
        s.rxfail = raw.get("rxfail", s.rxfail)
        return s


# CLI name -> FcConfig attribute, for the one-to-one fields.
_DIRECT = {
    "level_limit": "level_limit", "iterm_limit": "iterm_limit", "iterm_windup": "iterm_windup",
    "pidsum_limit": "pidsum_limit", "pidsum_limit_yaw": "pidsum_limit_yaw", "tpa_rate": "tpa_rate",
    "tpa_breakpoint": "tpa_breakpoint", "thr_mid": "thr_mid", "thr_expo": "thr_expo",
    "throttle_limit_percent": "throttle_limit_percent", "gyro_lowpass_hz": "gyro_lowpass_hz",
    "gyro_lowpass2_hz": "gyro_lowpass2_hz", "dterm_lowpass_hz": "dterm_lowpass_hz",
    "dterm_lowpass2_hz": "dterm_lowpass2_hz", "acc_lpf_hz": "acc_lpf_hz",
    "gyro_calib_duration": "gyro_calib_duration", "gyro_calib_noise_limit": "moron_threshold",
    "small_angle": "small_angle", "pwr_on_arm_grace": "pwr_on_arm_grace", "mid_rc": "midrc",
    "min_check": "mincheck", "max_check": "maxcheck", "rx_min_usec": "rx_min_usec", "rx_max_usec": "rx_max_usec",
    "failsafe_delay": "failsafe_delay", "failsafe_throttle_low_delay": "failsafe_throttle_low_delay",
    "dshot_idle_value": "dshot_idle_value", "min_throttle": "min_throttle", "max_throttle": "max_throttle",
    "min_command": "min_command", "vbat_min_cell_voltage": "vbat_min_cell_voltage",
    "vbat_max_cell_voltage": "vbat_max_cell_voltage", "vbat_warning_cell_voltage": "vbat_warning_cell_voltage",
    "bat_capacity": "battery_capacity", "serial_update_rate_hz": "serial_update_rate_hz",
}  # fmt: skip


class Eeprom:
    """Where EEPROM writes go: a file (JSON, written atomically) or, with no path, memory only (kept across the
    FC's own reboots within one process)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self._saved: str | None = None

    def load(self) -> Settings | None:
        """The saved settings, or None when nothing was ever saved. ValueError names the file where it is bad."""
        text = self._saved
        if text is None and self.path is not None and self.path.exists():
            try:
                text = self.path.read_text()
                Settings.from_json(text)
            except (OSError, ValueError, TypeError, KeyError) as e:
                raise ValueError(f"eeprom {self.path}: {e}") from None
            self._saved = text
        return None if text is None else Settings.from_json(text)

    def save(self, settings: Settings) -> None:
        text = settings.to_json()
        if self.path is not None:
            from learner.paths import atomic_write

            atomic_write(self.path, lambda fh: fh.write(text.encode()))
        self._saved = text
