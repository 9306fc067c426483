"""The ICM-20602 6-axis IMU of the paper's CLRACING F7, at register level behind an spidev-style SPI port.

The chip is sampled from the sim's truth (body rates and specific force, FLU body axes; the chip is mounted
with its X forward, Y left, Z up, Betaflight's CW0 alignment) once per physics step. Its 8 kHz gyro output is
decimated to the 2 kHz the PID loop reads, without averaging, as a real 8 kHz chip read at 2 kHz would be.
Per sample it adds, in this order: scale error, bias, white noise, the configured DLPF (a first-order
low-pass at the DLPF's -3 dB corner), quantisation to the configured full scale, and saturation.

Numbers (datasheet DS-000176 front page, and choices where it gives none):
- noise density: gyro 4 mdps/sqrt(Hz), accel 100 ug/sqrt(Hz); per-sample sigma = density * sqrt(noise
  bandwidth) with a first-order filter's noise bandwidth, pi/2 times its corner frequency.
- scale error: gyro sensitivity tolerance +-1 %: drawn per axis, sigma 0.5 %, clipped to +-1 %; the
  accelerometer is given the same.
- bias: the datasheet front page gives none. Chosen: gyro zero-rate offset sigma 0.5 dps per axis
  (Betaflight calibrates it away at boot), accel zero-g offset sigma 15 mg per axis (removed by the FC's
  accelerometer calibration).
- temperature: a fixed die temperature (config), TEMP_OUT = (T - 25) * 326.8.
Every draw comes from one seeded generator: the same seed gives the same chip, sample for sample.

Output data rate (the data registers and DATA_RDY): FCHOICE_B != 0 runs the chip at 32 kHz and DLPF_CFG 0 or 7
at 8 kHz, both faster than it is sampled here, so every sample is new data; DLPF_CFG 1..6 runs it at 1 kHz,
divided by 1 + SMPLRT_DIV (the datasheet's SAMPLE_RATE = INTERNAL_SAMPLE_RATE / (1 + SMPLRT_DIV), which
applies only there). Between output samples the filters run on, and the data registers and DATA_RDY hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from harness.cage import FT
from harness.imu._sample import Sampler
from harness.sim import Sim

# Register map (the subset the datasheet lists and drivers touch).
SMPLRT_DIV = 0x19
CONFIG = 0x1A
GYRO_CONFIG = 0x1B
ACCEL_CONFIG = 0x1C
ACCEL_CONFIG2 = 0x1D
INT_PIN_CFG = 0x37
INT_ENABLE = 0x38
INT_STATUS = 0x3A
ACCEL_XOUT_H = 0x3B
TEMP_OUT_H = 0x41
GYRO_XOUT_H = 0x43
SIGNAL_PATH_RESET = 0x68
ACCEL_INTEL_CTRL = 0x69
USER_CTRL = 0x6A
PWR_MGMT_1 = 0x6B
PWR_MGMT_2 = 0x6C
I2C_IF = 0x70
WHO_AM_I = 0x75

WHO_AM_I_ICM20602 = 0x12
READ = 0x80
SPI_MAX_SPEED_HZ = 10_000_000
SPIDEV_BUFSIZ = 4096  # the kernel spidev module's default bufsiz, py-spidev's largest xfer
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)  # GYRO_CONFIG FS_SEL 0..3
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)  # ACCEL_CONFIG FS_SEL 0..3
GYRO_DLPF_HZ = (250.0, 176.0, 92.0, 41.0, 20.0, 10.0, 5.0, 3281.0)  # CONFIG DLPF_CFG 0..7
ACCEL_DLPF_HZ = (218.1, 218.1, 99.0, 44.8, 21.2, 10.2, 5.1, 420.0)  # ACCEL_CONFIG2 A_DLPF_CFG 0..7
ACCEL_DLPF_BYPASS_HZ = 1046.0  # ACCEL_CONFIG2 bit3 (ACCEL_FCHOICE_B)
STANDARD_GRAVITY = 9.80665
_RESET_VALUES = {PWR_MGMT_1: 0x41, WHO_AM_I: WHO_AM_I_ICM20602}
_READ_ONLY = frozenset({WHO_AM_I, INT_STATUS, *range(ACCEL_XOUT_H, GYRO_XOUT_H + 6)})
_NOISE_BLOCK = 4096  # samples of noise drawn at once (drawing one at a time costs more than the sample itself)


@dataclass(frozen=True)
class Icm20602Config:
    """[imu] table: the chip's error model; see the module docstring for where the numbers come from."""

    seed: int = 0
    gyro_noise_density_dps_rthz: float = 0.004
    accel_noise_density_g_rthz: float = 100e-6
    gyro_bias_sigma_dps: float = 0.5
    accel_bias_sigma_g: float = 0.015
    scale_error_sigma: float = 0.005
    scale_error_max: float = 0.01
    temperature_c: float = 35.0

    def __post_init__(self) -> None:
        for name in ("gyro_noise_density_dps_rthz", "accel_noise_density_g_rthz", "gyro_bias_sigma_dps",
                     "accel_bias_sigma_g", "scale_error_sigma", "scale_error_max"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"imu {name}={value!r} must be a finite number >= 0")
        if not -40.0 <= self.temperature_c <= 85.0:
            raise ValueError(f"imu temperature_c={self.temperature_c!r} is outside the part's -40..85 C")


class Icm20602:
    """The chip: a 128-byte register file, written over SPI, whose data registers `sample` refreshes."""

    def __init__(self, config: Icm20602Config | None = None, sample_rate_hz: float = 2000.0) -> None:
        self.config = config or Icm20602Config()
        self.sample_rate_hz = sample_rate_hz
        c = self.config
        self._rng = np.random.default_rng(c.seed)
        self.scale_error = tuple(np.clip(self._rng.normal(0.0, c.scale_error_sigma, 6), -c.scale_error_max,
                                         c.scale_error_max).tolist())  # fmt: skip
        self.gyro_bias_dps = tuple(self._rng.normal(0.0, c.gyro_bias_sigma_dps, 3).tolist())
        self.accel_bias_g = tuple(self._rng.normal(0.0, c.accel_bias_sigma_g, 3).tolist())
        d, g = 180.0 / math.pi, 1.0 / STANDARD_GRAVITY
        # The signal path per sample is compiled (_sample.c): at 2 kHz beside the FC it cost as much as the FC.
        self._sampler = Sampler(
            tuple(u * (1.0 + e) for u, e in zip((d, d, d, g, g, g), self.scale_error, strict=True)),
            self.gyro_bias_dps + self.accel_bias_g,
            GYRO_XOUT_H,
            ACCEL_XOUT_H,
            INT_STATUS,
        )
        self.regs = bytearray(128)
        self.reset()

    def reset(self) -> None:
        """Power-on / PWR_MGMT_1 DEVICE_RESET: registers to their reset values, filters emptied."""
        self.regs[:] = bytes(128)
        for reg, value in _RESET_VALUES.items():
            self.regs[reg] = value
        self._sampler.clear()
        self._configure()

    def _configure(self) -> None:
        """Derive the sampling constants from the configuration registers after any write."""
        r = self.regs
        # FCHOICE_B != 0 bypasses the gyro DLPF (8173 / 3281 Hz bandwidth); treated as the widest setting.
        gyro_hz = GYRO_DLPF_HZ[7] if r[GYRO_CONFIG] & 3 else GYRO_DLPF_HZ[r[CONFIG] & 7]
        accel_hz = ACCEL_DLPF_BYPASS_HZ if r[ACCEL_CONFIG2] & 0x08 else ACCEL_DLPF_HZ[r[ACCEL_CONFIG2] & 7]
        # Accelerometer output rate: 1 kHz through its DLPF, 4 kHz when bypassed; sampled no faster than we run.
        # The first sample after a configuration carries an accelerometer reading.
        accel_every = max(1, round(self.sample_rate_hz / (4000.0 if r[ACCEL_CONFIG2] & 0x08 else 1000.0)))
        dt = 1.0 / self.sample_rate_hz
        c = self.config
        self._sampler.configure(
            1.0 - math.exp(-2 * math.pi * gyro_hz * dt),
            1.0 - math.exp(-2 * math.pi * accel_hz * dt * accel_every),
            c.gyro_noise_density_dps_rthz * math.sqrt(math.pi / 2 * gyro_hz),
            c.accel_noise_density_g_rthz * math.sqrt(math.pi / 2 * accel_hz),
            GYRO_LSB_PER_DPS[(r[GYRO_CONFIG] >> 3) & 3],
            ACCEL_LSB_PER_G[(r[ACCEL_CONFIG] >> 3) & 3],
            accel_every,
        )
        self._asleep = bool(r[PWR_MGMT_1] & 0x40)
        divided = not r[GYRO_CONFIG] & 3 and 1 <= r[CONFIG] & 7 <= 6
        self.output_rate_hz = 1000.0 / (1 + r[SMPLRT_DIV]) if divided else (32000.0 if r[GYRO_CONFIG] & 3 else 8000.0)
        self._output_phase = 1.0  # the first sample after a configuration is output at once
        temp_raw = round((c.temperature_c - 25.0) * 326.8)  # in range for the part's -40..85 C
        r[TEMP_OUT_H : TEMP_OUT_H + 2] = temp_raw.to_bytes(2, "big", signed=True)

    # -- SPI side -------------------------------------------------------------------------------------
    def transfer(self, tx: list[int]) -> list[int]:
        """One chip-select-low transaction: first byte the address (bit 7 = read), then data; auto-increment."""
        if not tx:
            return []
        addr = tx[0] & 0x7F
        n = len(tx) - 1
        r = self.regs
        if tx[0] & READ:
            end = addr + n
            # The address wraps at the end of the register space.
            out = [0, *r[addr:end]] if end <= 128 else [0, *(r[(addr + i) & 0x7F] for i in range(n))]
            if addr <= INT_STATUS < end:
                r[INT_STATUS] = 0  # INT_STATUS clears on read
            return out
        for i, value in enumerate(tx[1:]):
            self._write(addr + i & 0x7F, value & 0xFF)
        return [0] * len(tx)

    def _write(self, reg: int, value: int) -> None:
        if reg in _READ_ONLY:
            return
        if reg == PWR_MGMT_1 and value & 0x80:
            self.reset()  # DEVICE_RESET self-clears
            return
        if reg == SIGNAL_PATH_RESET:
            self._sampler.clear()
            return  # self-clearing strobe bits
        self.regs[reg] = value
        self._configure()

    # -- sensor side ---------------------------------------------------------------------------------
    def sample(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> None:
        """Take one sample: body rates (rad/s) and specific force (m/s^2), FLU axes at the chip."""
        if self._asleep:
            return
        held = None
        if self.output_rate_hz < self.sample_rate_hz:  # not every sample is an output sample
            if self._output_phase >= 1.0 - 1e-9:
                self._output_phase -= 1.0
            else:
                held = bytes(self.regs[ACCEL_XOUT_H : GYRO_XOUT_H + 6]), self.regs[INT_STATUS]
            self._output_phase += self.output_rate_hz / self.sample_rate_hz
        if not self._sampler.sample(self.regs, gx, gy, gz, ax, ay, az):
            self._sampler.set_noise(self._rng.standard_normal((_NOISE_BLOCK, 6)))
            self._sampler.sample(self.regs, gx, gy, gz, ax, ay, az)
        if held is not None:
            self.regs[ACCEL_XOUT_H : GYRO_XOUT_H + 6], self.regs[INT_STATUS] = held


class SpiDev:
    """The subset of py-spidev's SpiDev the FC uses, wired to emulated chips instead of /dev/spidevB.D.

    `wiring` maps (bus, chip select) to a chip. Both xfer and xfer2 hold chip select low for the whole list,
    as py-spidev does (they differ only in a CS_HIGH workaround). A mode other than 0 or 3, or a clock above
    the chip's 10 MHz, reads back 0xFF: the chip no longer meets the bus timing, so nothing valid comes out.

    What py-spidev 3.x refuses is refused with its exception and text (spidev_module.c): an empty transfer
    (TypeError "Empty argument list."), one over the spidev buffer, 4096 bytes by default (OverflowError;
    the kernel's spidev `bufsiz`, checked by py-spidev before the ioctl), and a mode above 3 (TypeError).
    """

    def __init__(self, wiring: Mapping[tuple[int, int], Icm20602]) -> None:
        self._wiring = wiring
        self._chip: Icm20602 | None = None
        self._mode = 0
        self.max_speed_hz = 500_000
        self.bits_per_word = 8

    @property
    def mode(self) -> int:
        return self._mode

    @mode.setter
    def mode(self, value: int) -> None:
        if not isinstance(value, int):
            raise TypeError("The mode attribute must be an integer")
        value &= 0xFF  # py-spidev stores it in a uint8_t before checking
        if value > 3:
            raise TypeError("The mode attribute must be an integerbetween 0 and 3.")  # sic, as py-spidev says
        self._mode = value

    def open(self, bus: int, device: int) -> None:
        chip = self._wiring.get((bus, device))
        if chip is None:
            raise FileNotFoundError(2, "No such file or directory", f"/dev/spidev{bus}.{device}")
        self._chip = chip

    def close(self) -> None:
        self._chip = None

    def xfer(self, values: list[int], speed_hz: int = 0, delay_usecs: int = 0, bits_per_word: int = 0) -> list[int]:
        return self.xfer2(values, speed_hz, delay_usecs, bits_per_word)

    def xfer2(self, values: list[int], speed_hz: int = 0, delay_usecs: int = 0, bits_per_word: int = 0) -> list[int]:
        n = len(values) & 0xFFFF  # py-spidev's length is a uint16_t
        if n == 0:
            raise TypeError("Empty argument list.")
        if n > SPIDEV_BUFSIZ:
            raise OverflowError(f"Argument list size exceeds {SPIDEV_BUFSIZ} bytes.")
        chip = self._chip
        if chip is None:
            raise OSError(9, "Bad file descriptor")  # what py-spidev raises on a closed device
        if self._mode not in (0, 3) or (speed_hz or self.max_speed_hz) > SPI_MAX_SPEED_HZ:
            return [0xFF] * len(values)
        return chip.transfer(values)


def imu_truth_reader(sim: Sim) -> Callable[[], tuple[float, float, float, float, float, float]]:
    """A function returning (p, q, r) rad/s and (ax, ay, az) m/s^2, FLU body axes, as Sim.state() gives them.

    Sim.state() assembles the whole state (about 6 us); the IMU needs these six numbers at 2 kHz, so it reads
    the same JSBSim properties directly, with the same FRD -> FLU sign flips. A test checks it against state().
    """
    pm = sim._fdm.get_property_manager()
    p, q, r, ax, ay, az = (
        pm.get_node(name, False).get_double_value
        for name in ("velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
                     "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2",
                     "accelerations/a-pilot-z-ft_sec2")
    )  # fmt: skip

    def read() -> tuple[float, float, float, float, float, float]:
        return (p(), -q(), -r(), ax() * FT, -ay() * FT, -az() * FT)

    return read
