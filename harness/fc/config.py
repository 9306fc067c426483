"""[fc] table: the emulated Betaflight 3.5 flight controller's settings, named as Betaflight's CLI names them.

Defaults are Betaflight 3.5.7's, except where the paper's drone differs (marked "paper drone").
Load with learner.config.from_toml(FcConfig, path, "fc").
"""

from __future__ import annotations

from dataclasses import dataclass

MOTOR_PROTOCOLS = ("PWM", "ONESHOT125", "ONESHOT42", "MULTISHOT", "DSHOT150", "DSHOT300", "DSHOT600")
THROTTLE_LIMIT_TYPES = ("OFF", "SCALE", "CLIP")
MAX_MODE_ACTIVATION_CONDITION_COUNT = 20


@dataclass(frozen=True)
class ModeRange:
    """One mode activation condition: box (permanent id) active while AUX channel in [start, end) steps."""

    permanent_id: int
    aux_channel: int  # 0 = AUX1 = rcData[4]
    start_step: int  # channel value 900 + 25 * step
    end_step: int


@dataclass(frozen=True)
class FcConfig:
    # PID profile: (P, I, D, F) per axis; LEVEL is (P = angle gain x10, I = horizon gain x10, D = transition).
    pid_roll: tuple[int, int, int, int] = (46, 45, 25, 60)
    pid_pitch: tuple[int, int, int, int] = (50, 50, 27, 60)
    pid_yaw: tuple[int, int, int, int] = (65, 45, 0, 60)
    pid_level: tuple[int, int, int] = (50, 50, 75)
    pid_mag: tuple[int, int, int] = (40, 0, 0)
    level_limit: int = 55  # angle mode maximum inclination, degrees
    iterm_limit: int = 150
    iterm_windup: int = 40  # percent of motor mix range above which I growth is scaled back
    pidsum_limit: int = 500
    pidsum_limit_yaw: int = 400
    tpa_rate: int = 10  # percent
    tpa_breakpoint: int = 1650
    # Rate profile: roll, pitch, yaw.
    rc_rates: tuple[int, int, int] = (100, 100, 100)
    rc_expo: tuple[int, int, int] = (0, 0, 0)
    rates: tuple[int, int, int] = (70, 70, 70)  # "super rate"
    thr_mid: int = 50
    thr_expo: int = 0
    # Paper drone: "a throttle application of 0 approximately keeps the drone hovering". 83 % puts the
    # centre stick on the full-battery hover command (~0.396) through DShot with 4.5 % idle.
    throttle_limit_type: str = "SCALE"
    throttle_limit_percent: int = 83
    # Filters.
    gyro_lowpass_hz: int = 100
    gyro_lowpass2_hz: int = 300
    dterm_lowpass_hz: int = 100
    dterm_lowpass2_hz: int = 200
    acc_lpf_hz: int = 10
    gyro_calib_duration: int = 125  # x10 ms
    moron_threshold: int = 48  # gyro counts of standard deviation that restart calibration
    # Accelerometer calibration (acc_calibration x, y, z counts). None: the drone was calibrated level on the
    # floor, which the FC does at boot over 400 samples, as Betaflight's calibration would have.
    acc_calibration: tuple[int, int, int] | None = None
    acc_trim: tuple[int, int] = (0, 0)  # pitch, roll (decidegrees), MSP_ACC_TRIM
    small_angle: int = 25
    pwr_on_arm_grace: int = 5  # seconds
    airmode: bool = False
    # RX.
    rcmap: str = "AETR1234"
    midrc: int = 1500
    mincheck: int = 1050
    maxcheck: int = 1900
    rx_min_usec: int = 885
    rx_max_usec: int = 2115
    # Paper drone: ARM on AUX1 high, ANGLE on AUX2 over its whole range, so the drone is always in angle mode.
    mode_ranges: tuple[ModeRange, ...] = (ModeRange(0, 0, 32, 48), ModeRange(1, 1, 0, 48))
    failsafe_delay: int = 4  # x0.1 s
    failsafe_throttle_low_delay: int = 100  # x0.1 s
    # Motors. Paper drone: 4-in-1 ESC on DShot600.
    motor_pwm_protocol: str = "DSHOT600"
    dshot_idle_value: int = 450  # 4.50 %
    min_throttle: int = 1070
    max_throttle: int = 2000
    min_command: int = 1000
    # Battery (MSP_BATTERY_CONFIG).
    vbat_min_cell_voltage: int = 33  # 0.1 V
    vbat_max_cell_voltage: int = 43
    vbat_warning_cell_voltage: int = 35
    battery_capacity: int = 0  # mAh
    name: str = ""
    # Serial port.
    baudrate: int = 115200
    # Paper drone: Betaflight's serial task runs at serial_update_rate_hz (default 100, range 100..2000) and
    # handles one MSP command per run. The paper's loop sends a command and reads the IMU every 9 ms, about
    # 330 commands a second, so its FC must have been set faster; 1000 Hz leaves room for polling.
    serial_update_rate_hz: int = 1000

    def __post_init__(self) -> None:
        # TOML gives mode ranges as tables or 4-element arrays; from_dict leaves them as they came.
        ranges = tuple(
            r if isinstance(r, ModeRange) else ModeRange(**r) if isinstance(r, dict) else ModeRange(*r)
            for r in self.mode_ranges
        )
        object.__setattr__(self, "mode_ranges", ranges)
        if self.motor_pwm_protocol not in MOTOR_PROTOCOLS:
            raise ValueError(f"fc motor_pwm_protocol {self.motor_pwm_protocol!r} is not one of {MOTOR_PROTOCOLS}")
        if self.throttle_limit_type not in THROTTLE_LIMIT_TYPES:
            raise ValueError(f"fc throttle_limit_type {self.throttle_limit_type!r} not in {THROTTLE_LIMIT_TYPES}")
        if not 25 <= self.throttle_limit_percent <= 100:
            raise ValueError(f"fc throttle_limit_percent {self.throttle_limit_percent} must be 25..100 (as in 3.5)")
        if sorted(self.rcmap[:4]) != sorted("AERT") or self.rcmap[4:] != "1234":
            raise ValueError(f"fc rcmap {self.rcmap!r} must be a permutation of AETR followed by 1234")
        if not self.rx_min_usec < self.mincheck < self.midrc < self.maxcheck < self.rx_max_usec:
            raise ValueError("fc needs rx_min_usec < mincheck < midrc < maxcheck < rx_max_usec")
        if len(self.mode_ranges) > MAX_MODE_ACTIVATION_CONDITION_COUNT:
            raise ValueError(f"fc has at most {MAX_MODE_ACTIVATION_CONDITION_COUNT} mode_ranges")
        if not 9600 <= self.baudrate <= 2_000_000:
            raise ValueError(f"fc baudrate {self.baudrate} must be 9600..2000000")
        if not 100 <= self.serial_update_rate_hz <= 2000:
            raise ValueError(f"fc serial_update_rate_hz {self.serial_update_rate_hz} must be 100..2000 (as in 3.5)")
        if len(self.name) > 16:
            raise ValueError("fc name is at most 16 characters (MAX_NAME_LENGTH)")
