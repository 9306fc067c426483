"""The emulated Betaflight 3.5 flight controller: scheduler, gyro/acc, attitude, RX, arming, failsafe, PID, mixer.

One `FlightController.step()` is one 2 kHz PID loop; the slower Betaflight tasks run on their own dividers
inside it (accelerometer 1 kHz, attitude 500 Hz, serial/MSP 100 Hz, battery 50 Hz, RX on each frame or
at 50 Hz). Time is the FC's own loop counter, so a flight is bit-identical for the same inputs.

Betaflight conventions throughout: body axes X forward, Y left, Z up (the gyro's own axes); roll + is right
wing down, pitch + is nose down, gyro yaw + is nose left; rcCommand[YAW] is negated so yaw stick right is a
negative (nose-right) rate. Names follow Betaflight's source where a reader will look for them.

Left out, on purpose or for time (each would change numbers a little, none changes the structure):
dynamic notch (the sim has no motor noise for it to track), anti-gravity, throttle boost, I-term rotation,
yaw spin recovery, runaway-takeoff prevention, horizon mode's level-strength transition (horizon flies as
angle+rate with the full horizon gain), the 3.5 atan2/acos approximations (exact maths is used).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from harness.fc import boxes as bx
from harness.fc._loop import Core
from harness.fc._loop import apply_betaflight_rates as apply_betaflight_rates  # re-exported
from harness.fc.config import FcConfig
from harness.fc.settings import Eeprom, Settings
from harness.imu.icm20602 import (
    ACCEL_CONFIG,
    ACCEL_XOUT_H,
    CONFIG,
    GYRO_CONFIG,
    GYRO_XOUT_H,
    INT_ENABLE,
    INT_PIN_CFG,
    PWR_MGMT_1,
    READ,
    SIGNAL_PATH_RESET,
    SMPLRT_DIV,
    USER_CTRL,
    WHO_AM_I,
    WHO_AM_I_ICM20602,
    SpiDev,
)

ROLL, PITCH, YAW, THROTTLE = 0, 1, 2, 3
PID_LOOP_US = 500  # 2 kHz: gyro 8 kHz, pid_process_denom 4
GYRO_SCALE = 1.0 / 16.4  # dps per count at 2000 dps full scale
MAX_SUPPORTED_RC_CHANNEL_COUNT = 18
NON_AUX_CHANNEL_COUNT = 4
MAX_INVALID_PULS_TIME_MS = 300
NEED_RX_SIGNAL_MAX_DELAY_US = 200_000  # DELAY_5_HZ for MSP RX
RX_PROCESS_PERIOD_US = 20_000  # rx channels are re-evaluated at 50 Hz without new frames
PERIOD_RXDATA_FAILURE_MS = 200
PERIOD_RXDATA_RECOVERY_MS = 200
FAILSAFE_POWER_ON_DELAY_US = 5_000_000
PWM_RANGE_MIN, PWM_RANGE_MAX = 1000, 2000
PWM_PULSE_MIN, PWM_PULSE_MAX = 750, 2250
CHANNEL_RANGE_MIN, CHANNEL_RANGE_MAX = 900, 2100
DSHOT_MIN_THROTTLE, DSHOT_MAX_THROTTLE, DSHOT_DISARM_COMMAND = 48, 2047, 0
ARM_DELAY_MS = 500
UART_RX_BUFFER_SIZE = 256
CLI_GUARD_US = 100_000  # mspProcessPendingRequest: '#' or 'R' acts after 100 ms without further bytes
REBOOT_CHARACTER = 0x52  # serialConfig reboot_character 'R'
BATTERY_TASK_DIVIDER = 40  # 50 Hz
# QUAD X, props in: {throttle, roll, pitch, yaw} for M1 rear right, M2 front right, M3 rear left, M4 front left.
# _loop.c (pid_and_mix) writes these rows out by hand; tests/test_fc_flight.py checks them against this table.
MIXER_QUADX = ((1.0, -1.0, 1.0, -1.0), (1.0, -1.0, -1.0, 1.0), (1.0, 1.0, 1.0, 1.0), (1.0, 1.0, -1.0, -1.0))

# Failsafe phases (flight/failsafe.h).
FAILSAFE_IDLE, FAILSAFE_RX_LOSS_DETECTED, FAILSAFE_LANDED = 0, 1, 3
FAILSAFE_RX_LOSS_MONITORING, FAILSAFE_RX_LOSS_RECOVERED = 4, 5


def pt1_gain(cutoff_hz: float, dt_s: float) -> float:
    """Betaflight's pt1FilterGain: k = dt / (RC + dt)."""
    if cutoff_hz <= 0:
        return 1.0  # filter off
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (rc + dt_s)


class _OnCore:
    """An attribute of the FC kept in its compiled core (_loop.c), read and, where the core allows, written."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, fc: FlightController, owner: type | None = None) -> object:
        return getattr(fc._core, self.name)

    def __set__(self, fc: FlightController, value: object) -> None:
        setattr(fc._core, self.name, value)


@dataclass(frozen=True)
class Battery:
    """What the FC's ADC reads: pack voltage, current, charge drawn."""

    voltage_v: float
    current_a: float
    drawn_mah: float


class SerialPort:
    """The FC side of its MSP UART: poll() returns the bytes that have arrived since, write() sends."""

    def poll(self) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError


class FlightController:
    """Betaflight 3.5.7 in angle mode on a CLRACING F7 with an ICM-20602 on SPI1, MSP on UART1."""

    armed = _OnCore()
    angle_mode = _OnCore()
    horizon_mode = _OnCore()
    gyro_zero = _OnCore()  # gyro calibration, counts
    gyro_adcf = _OnCore()  # filtered gyro, deg/s
    acc_adc = _OnCore()  # accelerometer less its zero, counts
    q = _OnCore()  # attitude quaternion w x y z, body -> earth
    r_mat = _OnCore()
    attitude = _OnCore()  # roll, pitch (decideg), yaw (decideg 0..3599)
    small_angle = _OnCore()  # tilt within small_angle
    rc_command = _OnCore()
    setpoint_rate = _OnCore()  # deg/s
    pid_i = _OnCore()
    pid_sum = _OnCore()
    motor = _OnCore()  # motor outputs, DShot values or PWM us

    def __init__(self, config: FcConfig, spi: SpiDev, battery: Callable[[], Battery], port: SerialPort | None = None,
                 settings: Settings | None = None, eeprom: Eeprom | None = None) -> None:  # fmt: skip
        from harness.fc.msp import MspHandler  # msp.py reads this module's state; imported here to avoid a cycle

        self.config = config
        self.port = port
        self._battery_fn = battery
        # The stored configuration that MSP and the CLI read and change; `config` is what this boot flies with.
        self.settings = settings if settings is not None else Settings.from_fc_config(config)
        self.eeprom = eeprom if eeprom is not None else Eeprom()
        self.cli = None  # the CLI session while the port is in CLI mode (interface/cli.c)
        self._pending_request: str | None = None  # '#' -> "cli", 'R' -> "reboot" (mspEvaluateNonMspData)
        self._serial_activity_us = 0
        self.reboot_requested = False
        self.on_reboot: Callable[[], None] | None = None  # set by the Board, which restarts the FC
        self.msp = MspHandler(self)
        c = config
        dt = PID_LOOP_US * 1e-6
        # The serial task: one MSP command per run (mspSerialProcess breaks after each command).
        self._serial_divider = max(1, round(1e6 / PID_LOOP_US / c.serial_update_rate_hz))
        self.loop = 0  # PID loops since boot
        self.time_us = 0

        # Sensors.
        self._spi = spi
        self._gyro_tx = [GYRO_XOUT_H | READ] + [0] * 6
        self._acc_tx = [ACCEL_XOUT_H | READ] + [0] * 6
        self._unpack3 = struct.Struct(">3h").unpack_from
        self.gyro_detected = self._gyro_init()
        self._gyro_cal_cycles = c.gyro_calib_duration * 10_000 // PID_LOOP_US
        self._gyro_cal = self._new_gyro_cal()

        # RX (rx/msp.c, rx/rx.c).
        self.channel_count = MAX_SUPPORTED_RC_CHANNEL_COUNT
        self._rcmap = [c.rcmap.index(ch) for ch in "AERT"] + list(range(4, MAX_SUPPORTED_RC_CHANNEL_COUNT))
        self._msp_frame = [0] * MAX_SUPPORTED_RC_CHANNEL_COUNT
        self._msp_frame_done = False
        self.rc_data = [c.midrc] * MAX_SUPPORTED_RC_CHANNEL_COUNT
        self.rc_data[THROTTLE] = c.rx_min_usec
        self._rc_invalid_puls_period_ms = [MAX_INVALID_PULS_TIME_MS] * MAX_SUPPORTED_RC_CHANNEL_COUNT
        self.rx_signal_received = False
        self._need_rx_signal_before_us = 0
        self._rx_next_update_at_us = 0
        self._last_rx_time_us = 0
        self.rx_refresh_rate_us = RX_PROCESS_PERIOD_US

        # Modes, arming, failsafe.
        self.mode_ranges = self.settings.mode_ranges  # one list: MSP_SET_MODE_RANGE acts at once, as in 3.5
        self.rc_mode_active: set[int] = set()  # permanent ids of boxes whose range is active
        self.arming_disable_flags = bx.ARMING_DISABLED_BOOT_GRACE_TIME | bx.ARMING_DISABLED_CALIBRATING
        self._had_rx = False
        self._rc_disarm_ticks = 0
        self._rc_sticks: tuple[int, ...] = ()
        self._rc_delay_ms = 0
        self._do_not_repeat = False
        self.failsafe_phase = FAILSAFE_IDLE
        self.failsafe_active = False
        self.failsafe_monitoring = False
        self.failsafe_mode = False  # FAILSAFE_MODE flight mode flag
        self.rx_link_up = False
        self._valid_rx_data_received_at_ms = 0
        self._valid_rx_data_failed_at_ms = 0
        self._rx_data_failure_period_ms = PERIOD_RXDATA_FAILURE_MS + c.failsafe_delay * 100
        self._receiving_rx_data_period_ms = 0
        self._receiving_rx_data_period_preset_ms = 0
        self._throttle_low_period_ms = 0

        # RC commands (fc/fc_rc.c): 3.5's default RC interpolation on R, P, Y and T runs in the core.
        self._lookup_throttle_rc = self._throttle_lookup()

        # Mixer and motors (flight/mixer.c).
        self._dshot = c.motor_pwm_protocol.startswith("DSHOT")
        if self._dshot:
            motor_output_low = DSHOT_MIN_THROTTLE + (DSHOT_MAX_THROTTLE - DSHOT_MIN_THROTTLE) * (
                c.dshot_idle_value / 10000.0
            )
            motor_output_high, disarm_motor_output = float(DSHOT_MAX_THROTTLE), float(DSHOT_DISARM_COMMAND)
        else:
            motor_output_low, motor_output_high = float(c.min_throttle), float(c.max_throttle)
            disarm_motor_output = float(c.min_command)
        throttle_limit = (
            c.throttle_limit_percent / 100.0
            if c.throttle_limit_type != "OFF" and c.throttle_limit_percent < 100
            else 1.0
        )

        # The 2 kHz hot path (gyro and acc filters, attitude, setpoints, PID with 3.5's gain scaling, mixer) is
        # compiled: _loop.c. Its state is read through the _OnCore attributes declared at the top of the class.
        pids = (c.pid_roll, c.pid_pitch, c.pid_yaw)
        self._core = Core(
            dt=dt,
            k_gyro1=pt1_gain(c.gyro_lowpass_hz, dt),
            k_gyro2=pt1_gain(c.gyro_lowpass2_hz, dt),
            gyro_scale=GYRO_SCALE,
            acc_biquad=self._biquad_lpf(c.acc_lpf_hz, 2 * dt),
            acc_zero=c.acc_calibration,
            kp=[0.032029 * p[0] for p in pids],
            ki=[0.244381 * p[1] for p in pids],
            kd=[0.000529 * p[2] for p in pids],
            kf=[0.013754 * p[3] for p in pids],
            level_gain=c.pid_level[0] / 10.0,
            horizon_gain=c.pid_level[1] / 10.0,
            iterm_windup_point_inv=1.0 / (1.0 - c.iterm_windup / 100.0),
            k_dterm1=pt1_gain(c.dterm_lowpass_hz, dt),
            k_dterm2=pt1_gain(c.dterm_lowpass2_hz, dt),
            tpa_breakpoint=c.tpa_breakpoint,
            tpa_rate=c.tpa_rate,
            level_limit=c.level_limit,
            trim_pitch=c.acc_trim[0],
            trim_roll=c.acc_trim[1],
            iterm_limit=c.iterm_limit,
            pidsum_limit=c.pidsum_limit,
            pidsum_limit_yaw=c.pidsum_limit_yaw,
            mincheck=c.mincheck,
            throttle_limit=throttle_limit,
            motor_output_low=motor_output_low,
            motor_output_high=motor_output_high,
            disarm_motor_output=disarm_motor_output,
            small_angle_cos_z=math.cos(math.radians(c.small_angle)),
            flags=(c.throttle_limit_type == "CLIP", c.airmode, self._dshot),
            rates=(*c.rc_rates, *c.rc_expo, *c.rates),
        )

        # Serial (MSP) and battery.
        self._uart_rx = bytearray()
        self.uart_overruns = 0
        self.battery = battery()
        self.battery_cell_count = min(int(self.battery.voltage_v * 10) // c.vbat_max_cell_voltage + 1, 8)

    # -- sensors -------------------------------------------------------------------------------------
    def _reg_write(self, reg: int, value: int) -> None:
        self._spi.xfer2([reg, value])

    def _gyro_init(self) -> bool:
        """mpuDetect + icm20689SpiGyroInit as 3.5 runs them; the 100 ms waits are boot time, not flight time."""
        spi = self._spi
        spi.open(0, 0)
        spi.mode = 3
        spi.max_speed_hz = 1_000_000  # configuration at the slow clock, as Betaflight does
        self._reg_write(PWR_MGMT_1, 0x80)
        if spi.xfer2([WHO_AM_I | READ, 0])[1] != WHO_AM_I_ICM20602:
            return False
        self._reg_write(USER_CTRL, 0x10)
        self._reg_write(SIGNAL_PATH_RESET, 0x03)
        self._reg_write(PWR_MGMT_1, 0x01)
        self._reg_write(GYRO_CONFIG, 0x18)  # INV_FSR_2000DPS
        self._reg_write(ACCEL_CONFIG, 0x18)  # INV_FSR_16G
        self._reg_write(CONFIG, 0x00)  # DLPF 250 Hz, 8 kHz
        self._reg_write(SMPLRT_DIV, 0x00)
        self._reg_write(INT_PIN_CFG, 0x10)
        self._reg_write(INT_ENABLE, 0x01)
        spi.max_speed_hz = 10_000_000  # data reads at the fast clock
        return True

    def _new_gyro_cal(self) -> list:
        return [0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # samples, sum, sum of squares

    @staticmethod
    def _biquad_lpf(cutoff_hz: float, dt_s: float) -> list[float]:
        """biquadFilterInitLPF (Butterworth, Q = 1/sqrt 2): coefficients b0 b1 b2 a1 a2."""
        omega = 2.0 * math.pi * cutoff_hz * dt_s
        sn, cs = math.sin(omega), math.cos(omega)
        alpha = sn / (2.0 * (1.0 / math.sqrt(2.0)))
        a0 = 1.0 + alpha
        b0 = (1.0 - cs) / 2.0 / a0
        return [b0, 2 * b0, b0, -2.0 * cs / a0, (1.0 - alpha) / a0]

    def _gyro_calibrate(self, raw: tuple[int, int, int]) -> None:
        """performGyroCalibration: average the raw gyro at rest; too much motion restarts it."""
        cal = self._gyro_cal
        cal[0] += 1
        for i in range(3):
            cal[1][i] += raw[i]
            cal[2][i] += raw[i] * raw[i]
        if cal[0] < self._gyro_cal_cycles:
            return
        n = cal[0]
        for i in range(3):
            var = max(cal[2][i] / n - (cal[1][i] / n) ** 2, 0.0)
            if math.sqrt(var) > self.config.moron_threshold:
                self._gyro_cal = self._new_gyro_cal()
                return
        self.gyro_zero = [cal[1][i] / n for i in range(3)]
        self._gyro_cal = None

    @property
    def calibrating(self) -> bool:
        return self._gyro_cal is not None or self._core.acc_calibrating

    # -- RX, modes, arming, failsafe -----------------------------------------------------------------
    def rx_msp_frame_receive(self, channels: list[int]) -> None:
        """rxMspFrameReceive: channels not sent are zeroed (and so go invalid)."""
        n = len(channels)
        self._msp_frame[:n] = channels
        self._msp_frame[n:] = [0] * (MAX_SUPPORTED_RC_CHANNEL_COUNT - n)
        self._msp_frame_done = True

    def _rx_update_check(self) -> bool:
        now = self.time_us
        if self.rx_signal_received and now >= self._need_rx_signal_before_us:
            self.rx_signal_received = False
        if self._msp_frame_done:
            self._msp_frame_done = False
            self.rx_signal_received = True
            self._need_rx_signal_before_us = now + NEED_RX_SIGNAL_MAX_DELAY_US
            return True
        return now >= self._rx_next_update_at_us

    def _calculate_rx_channels_and_update_failsafe(self) -> None:
        c = self.config
        now_ms = self.time_us // 1000
        self._rx_next_update_at_us = self.time_us + RX_PROCESS_PERIOD_US
        use_rx = self.rx_signal_received
        flight_channels_valid = True
        for ch in range(self.channel_count):
            sample = self._msp_frame[self._rcmap[ch]]
            if ch < NON_AUX_CHANNEL_COUNT and sample != 0:
                # applyRxChannelRangeConfiguraton with the default 1000..2000 range: identity, then constrained.
                sample = min(max(sample, PWM_PULSE_MIN), PWM_PULSE_MAX)
            if use_rx and c.rx_min_usec <= sample <= c.rx_max_usec:
                self._rc_invalid_puls_period_ms[ch] = now_ms + MAX_INVALID_PULS_TIME_MS
            elif now_ms < self._rc_invalid_puls_period_ms[ch]:
                continue  # hold the last value for MAX_INVALID_PULS_TIME
            else:
                sample = self._rxfail_value(ch)
                if ch < NON_AUX_CHANNEL_COUNT:
                    flight_channels_valid = False
            self.rc_data[ch] = sample
        if flight_channels_valid and bx.BOX_FAILSAFE not in self.rc_mode_active:
            self._failsafe_on_valid_data_received(now_ms)
        else:
            self._failsafe_on_valid_data_failed(now_ms)
            for ch in range(self.channel_count):
                self.rc_data[ch] = self._rxfail_value(ch)

    def _rxfail_value(self, ch: int) -> int:
        """rx_failsafe 'auto' for sticks (centre, throttle at rx_min_usec), 'hold' for AUX."""
        if ch == THROTTLE:
            return self.config.rx_min_usec
        if ch < NON_AUX_CHANNEL_COUNT:
            return self.config.midrc
        return self.rc_data[ch]

    def _failsafe_on_valid_data_received(self, now_ms: int) -> None:
        self._valid_rx_data_received_at_ms = now_ms
        if now_ms - self._valid_rx_data_failed_at_ms > PERIOD_RXDATA_RECOVERY_MS:
            self.rx_link_up = True
            self.arming_disable_flags &= ~bx.ARMING_DISABLED_RX_FAILSAFE

    def _failsafe_on_valid_data_failed(self, now_ms: int) -> None:
        self.arming_disable_flags |= bx.ARMING_DISABLED_RX_FAILSAFE
        self._valid_rx_data_failed_at_ms = now_ms
        if now_ms - self._valid_rx_data_received_at_ms > self._rx_data_failure_period_ms:
            self.rx_link_up = False

    def _failsafe_update_state(self) -> None:
        """failsafeUpdateState with failsafe_procedure DROP."""
        if not self.failsafe_monitoring:
            return
        c = self.config
        now_ms = self.time_us // 1000
        receiving = self.rx_link_up
        reprocess = True
        while reprocess:
            reprocess = False
            phase = self.failsafe_phase
            if phase == FAILSAFE_IDLE:
                if self.armed:
                    if not self._throttle_low():
                        self._throttle_low_period_ms = now_ms + c.failsafe_throttle_low_delay * 100
                    if not receiving:
                        self._failsafe_activate()
                        if now_ms > self._throttle_low_period_ms:
                            # "just disarm": throttle was low for failsafe_throttle_low_delay
                            self.failsafe_phase = FAILSAFE_LANDED
                            self._receiving_rx_data_period_preset_ms = 1000
                        else:
                            self.failsafe_phase = FAILSAFE_RX_LOSS_DETECTED
                        reprocess = True
                else:
                    self.failsafe_mode = not receiving
                    self._throttle_low_period_ms = 0
            elif phase == FAILSAFE_RX_LOSS_DETECTED:
                if receiving:
                    self.failsafe_phase = FAILSAFE_RX_LOSS_RECOVERED
                else:
                    self._failsafe_activate()
                    self.failsafe_phase = FAILSAFE_LANDED  # DROP: skip the landing stage
                    self._receiving_rx_data_period_preset_ms = 3000
                reprocess = True
            elif phase == FAILSAFE_LANDED:
                self.arming_disable_flags |= bx.ARMING_DISABLED_FAILSAFE
                self.disarm()
                self._receiving_rx_data_period_ms = now_ms + self._receiving_rx_data_period_preset_ms
                self.failsafe_phase = FAILSAFE_RX_LOSS_MONITORING
                reprocess = True
            elif phase == FAILSAFE_RX_LOSS_MONITORING:
                if receiving:
                    if now_ms > self._receiving_rx_data_period_ms and not (
                        not self._using_sticks_for_arming() and bx.BOX_ARM in self.rc_mode_active
                    ):
                        self.arming_disable_flags &= ~bx.ARMING_DISABLED_FAILSAFE
                        self.failsafe_phase = FAILSAFE_RX_LOSS_RECOVERED
                        reprocess = True
                else:
                    self._receiving_rx_data_period_ms = now_ms + self._receiving_rx_data_period_preset_ms
            elif phase == FAILSAFE_RX_LOSS_RECOVERED:
                self._throttle_low_period_ms = now_ms + c.failsafe_throttle_low_delay * 100
                self.failsafe_phase = FAILSAFE_IDLE
                self.failsafe_active = False
                self.failsafe_mode = False
                reprocess = True

    def _failsafe_activate(self) -> None:
        self.failsafe_active = True
        self.failsafe_mode = True

    def _throttle_low(self) -> bool:
        return self.rc_data[THROTTLE] < self.config.mincheck

    def _using_sticks_for_arming(self) -> bool:
        return not any(m is not None and m.permanent_id == bx.BOX_ARM for m in self.mode_ranges)

    def _update_activated_modes(self) -> None:
        active = set()
        for m in self.mode_ranges:
            if m is None or m.start_step >= m.end_step or m.aux_channel + NON_AUX_CHANNEL_COUNT >= self.channel_count:
                continue
            v = min(max(self.rc_data[m.aux_channel + NON_AUX_CHANNEL_COUNT], CHANNEL_RANGE_MIN), CHANNEL_RANGE_MAX)
            if CHANNEL_RANGE_MIN + 25 * m.start_step <= v < CHANNEL_RANGE_MIN + 25 * m.end_step:
                active.add(m.permanent_id)
        self.rc_mode_active = active

    def update_arming_status(self) -> None:
        """updateArmingStatus: recompute the arming-disable flags that depend on the current state."""
        if self.armed:
            return
        c = self.config
        f = self.arming_disable_flags
        if self.time_us >= c.pwr_on_arm_grace * 1_000_000:
            f &= ~bx.ARMING_DISABLED_BOOT_GRACE_TIME
        arm_box = bx.BOX_ARM in self.rc_mode_active
        if not self._using_sticks_for_arming():
            have_rx = self.rx_signal_received
            if not self._had_rx and have_rx and arm_box:
                f |= bx.ARMING_DISABLED_BAD_RX_RECOVERY
            elif have_rx and not arm_box:
                f &= ~bx.ARMING_DISABLED_BAD_RX_RECOVERY
            self._had_rx = have_rx
        f = (
            f | bx.ARMING_DISABLED_BOXFAILSAFE
            if bx.BOX_FAILSAFE in self.rc_mode_active
            else f & ~bx.ARMING_DISABLED_BOXFAILSAFE
        )
        f = f & ~bx.ARMING_DISABLED_THROTTLE if self._throttle_low() else f | bx.ARMING_DISABLED_THROTTLE
        f = f & ~bx.ARMING_DISABLED_ANGLE if self.small_angle else f | bx.ARMING_DISABLED_ANGLE
        f = f | bx.ARMING_DISABLED_CALIBRATING if self.calibrating else f & ~bx.ARMING_DISABLED_CALIBRATING
        if any(m is not None and m.permanent_id == bx.BOX_PREARM for m in self.mode_ranges):
            f = (
                f & ~bx.ARMING_DISABLED_NOPREARM
                if bx.BOX_PREARM in self.rc_mode_active
                else f | bx.ARMING_DISABLED_NOPREARM
            )
        else:
            f &= ~bx.ARMING_DISABLED_NOPREARM
        if not self._using_sticks_for_arming():
            if f & ~bx.ARMING_DISABLED_ARM_SWITCH and arm_box:
                f |= bx.ARMING_DISABLED_ARM_SWITCH
            elif not arm_box:
                f &= ~bx.ARMING_DISABLED_ARM_SWITCH
        self.arming_disable_flags = f

    def try_arm(self) -> None:
        self.update_arming_status()
        if not self.arming_disable_flags and not self.armed:
            self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def _process_rc_stick_positions(self, delta_ms: int) -> None:
        """rc_controls.c: the ARM switch when a mode range uses it, else stick arming (throttle low, yaw right)."""
        if not self._using_sticks_for_arming():
            if bx.BOX_ARM in self.rc_mode_active:
                self._rc_disarm_ticks = 0
                self.try_arm()
            else:
                if self.armed and self.rx_signal_received and not self.failsafe_active:
                    self._rc_disarm_ticks += 1
                    if self._rc_disarm_ticks > 3:
                        self.disarm()
            return
        c = self.config
        # Stick positions as rcSticks: each of R, P, Y, T low (< mincheck), centre or high (> maxcheck).
        sticks = tuple(0 if v < c.mincheck else 2 if v > c.maxcheck else 1 for v in self.rc_data[:4])
        if sticks == self._rc_sticks:
            self._rc_delay_ms = min(self._rc_delay_ms + delta_ms, 60_000)
        else:
            self._rc_delay_ms = 0
            self._do_not_repeat = False
        self._rc_sticks = sticks
        roll, pitch, yaw, throttle = sticks
        if self._rc_delay_ms < ARM_DELAY_MS or self._do_not_repeat or (roll, pitch, throttle) != (1, 1, 0):
            return
        if yaw == 0 and self.armed:
            self._do_not_repeat = True
            self.disarm()
        elif yaw == 2 and not self.armed:
            self._do_not_repeat = True
            self.try_arm()

    def _process_rx(self) -> None:
        """taskUpdateRxMain: channels, failsafe, arming, flight modes, then the new rcCommand."""
        self._calculate_rx_channels_and_update_failsafe()
        now = self.time_us
        if now > FAILSAFE_POWER_ON_DELAY_US:
            self.failsafe_monitoring = True
        self._failsafe_update_state()
        if self._throttle_low() and not self.config.airmode:
            self.pid_i = [0.0, 0.0, 0.0]  # pidResetITerm; pid_at_min_throttle ON keeps stabilising
        delta_ms = (now - self._last_rx_time_us) // 1000
        self._process_rc_stick_positions(delta_ms)
        self._update_activated_modes()
        self.angle_mode = bx.BOX_ANGLE in self.rc_mode_active or self.failsafe_active
        self.horizon_mode = not self.angle_mode and bx.BOX_HORIZON in self.rc_mode_active
        self.rx_refresh_rate_us = min(max(now - self._last_rx_time_us, 1000), 30_000)
        self._last_rx_time_us = now
        self._update_rc_commands()
        self.update_arming_status()

    def _throttle_lookup(self) -> list[int]:
        """generateThrottleCurve: thr_mid / thr_expo lookup, 12 points."""
        c = self.config
        table = []
        for i in range(12):
            tmp = 10 * i - c.thr_mid
            y = c.thr_mid if tmp < 0 else 100 - c.thr_mid
            y = y or 1
            v = 10 * c.thr_mid + tmp * (100 - c.thr_expo + c.thr_expo * (tmp * tmp) // (y * y)) // 10
            table.append(PWM_RANGE_MIN + (PWM_RANGE_MAX - PWM_RANGE_MIN) * v // 1000)
        return table

    def _update_rc_commands(self) -> None:
        """updateRcCommands, then arm RC interpolation towards the new values over the measured frame interval."""
        c = self.config
        target = [0.0, 0.0, 0.0, 0.0]
        for axis in range(3):
            tmp = min(abs(self.rc_data[axis] - c.midrc), 500)
            if axis == YAW:
                tmp = -tmp
            target[axis] = float(-tmp if self.rc_data[axis] < c.midrc else tmp)
        tmp = min(max(self.rc_data[THROTTLE], c.mincheck), PWM_RANGE_MAX)
        tmp = (tmp - c.mincheck) * PWM_RANGE_MIN // (PWM_RANGE_MAX - c.mincheck)
        t3 = tmp // 100
        lut = self._lookup_throttle_rc
        target[THROTTLE] = float(lut[t3] + (tmp - t3 * 100) * (lut[min(t3 + 1, 11)] - lut[t3]) // 100)
        self._core.rc_target(target, self.rx_refresh_rate_us // PID_LOOP_US)

    # -- serial / battery ----------------------------------------------------------------------------
    def _serial_task(self) -> None:
        """taskHandleSerial: the CLI takes every byte while it runs; else one MSP command per run, and a '#' or
        'R' outside a frame, when disarmed, asks for the CLI or a reboot after 100 ms of quiet."""
        if self.port is None:
            return
        data = self.port.poll()
        if data:
            room = UART_RX_BUFFER_SIZE - len(self._uart_rx)
            if len(data) > room:
                self.uart_overruns += len(data) - room  # the UART ring buffer overflows: bytes lost
                data = data[:room]
            self._uart_rx += data
        buf = self._uart_rx
        if self.cli is not None:
            if buf:
                out = self.cli.feed(bytes(buf))
                buf.clear()
                if out:
                    self.port.write(out)
            return
        if not buf:
            if self._pending_request and self.time_us - self._serial_activity_us >= CLI_GUARD_US:
                self._process_pending_request()
            return
        self._serial_activity_us = self.time_us
        self._pending_request = None
        parser = self.msp.parser
        if not self.armed and (0x23 in buf or REBOOT_CHARACTER in buf):
            # Byte by byte, so that a '#' or 'R' between frames is seen where 3.5.7 sees it.
            frame, used = None, 0
            for c in buf:
                used += 1
                if parser.idle and c != 0x24:  # not consumed by the MSP parser
                    if c == 0x23:
                        self._pending_request = "cli"
                    elif c == REBOOT_CHARACTER:
                        self._pending_request = "reboot"
                    continue
                frame = parser.feed_byte(c)
                if frame is not None:
                    break
        else:
            frame, used = parser.next_frame(buf)
        del buf[:used]
        if frame is not None:
            self.port.write(self.msp.process(frame))
            if self.msp.reboot_pending:
                self.msp.reboot_pending = False
                self.request_reboot()

    def _process_pending_request(self) -> None:
        request, self._pending_request = self._pending_request, None
        if request == "cli":
            from harness.fc.cli import Cli

            self.cli = Cli(self)
            self.port.write(self.cli.enter())
            self.arming_disable_flags |= bx.ARMING_DISABLED_CLI
        elif request == "reboot":
            self.request_reboot()  # 3.5.7 resets to the bootloader; there is none here, so it boots again

    def request_reboot(self) -> None:
        """systemReset: the Board restarts the FC from the saved settings (unsaved changes are lost)."""
        self.reboot_requested = True
        self.cli = None
        if self.on_reboot is not None:
            self.on_reboot()

    def save_settings(self) -> None:
        """writeEEPROM: the live settings, mode ranges included, to the eeprom."""
        self.eeprom.save(self.settings)

    def _battery_task(self) -> None:
        self.battery = self._battery_fn()

    # -- the 2 kHz loop ------------------------------------------------------------------------------
    def step(self) -> tuple[float, float, float, float]:
        """One PID loop: read the gyro over SPI, filter, run the due tasks, PID, mix. Returns M1..M4 in [0, 1]."""
        loop = self.loop
        self.loop = loop + 1
        self.time_us = loop * PID_LOOP_US
        core = self._core
        spi = self._spi

        # Gyro: 6-byte burst from GYRO_XOUT_H; the core removes the calibrated zero, then PT1 100 Hz, PT1 300 Hz.
        rx = spi.xfer2(self._gyro_tx)
        if self._gyro_cal is not None:
            self._gyro_calibrate(self._unpack3(bytes(rx), 1))
        core.gyro(rx)
        # accUpdate at 1 kHz: 10 Hz biquad, calibration, zero offset, accumulated for the attitude.
        if loop & 1 == 0:
            core.acc(spi.xfer2(self._acc_tx), loop)
        # imuCalculateEstimatedAttitude at 500 Hz: Mahony filter on the averaged gyro and accelerometer.
        if loop & 3 == 0:
            core.attitude_update(self.time_us)
        if self._rx_update_check():
            self._process_rx()
        if loop % self._serial_divider == 0:
            self._serial_task()
        if loop % BATTERY_TASK_DIVIDER == 0:
            self._battery_task()
        # One RC interpolation step towards the latest frame's rcCommand, then pidController and mixTable.
        return core.pid_and_mix()

    def motor_to_external(self, value: float) -> int:
        """convertMotorToExternal, as MSP_MOTOR reports it."""
        v = int(value)
        if self._dshot:
            if v == DSHOT_DISARM_COMMAND:
                return PWM_RANGE_MIN
            return (
                (PWM_RANGE_MAX - (PWM_RANGE_MIN + 1))
                * (v - DSHOT_MIN_THROTTLE)
                // (DSHOT_MAX_THROTTLE - DSHOT_MIN_THROTTLE)
                + PWM_RANGE_MIN
                + 1
            )
        return v
