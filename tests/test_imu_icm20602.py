"""ICM-20602 emulation: register interface as the datasheet gives it, samples against the sim's truth."""

from __future__ import annotations

import math
import statistics

import pytest

from harness.imu.icm20602 import (
    ACCEL_CONFIG,
    GYRO_CONFIG,
    GYRO_XOUT_H,
    PWR_MGMT_1,
    READ,
    WHO_AM_I,
    Icm20602,
    Icm20602Config,
    SpiDev,
    imu_truth_reader,
)
from harness.sim import Sim, SimConfig, Start


def spi_for(chip: Icm20602) -> SpiDev:
    spi = SpiDev({(0, 0): chip})
    spi.open(0, 0)
    spi.mode = 3
    spi.max_speed_hz = 1_000_000
    return spi


def read(spi: SpiDev, reg: int, n: int) -> list[int]:
    return spi.xfer2([reg | READ] + [0] * n)[1:]


def counts(b: list[int]) -> list[int]:
    return [int.from_bytes(bytes(b[i : i + 2]), "big", signed=True) for i in range(0, len(b), 2)]


def test_identity_reset_and_bus() -> None:
    chip = Icm20602()
    spi = spi_for(chip)
    assert read(spi, WHO_AM_I, 1) == [0x12]
    assert read(spi, PWR_MGMT_1, 1) == [0x41]  # reset value: asleep, auto clock
    spi.xfer2([GYRO_CONFIG, 0x18])
    assert read(spi, GYRO_CONFIG, 1) == [0x18]
    spi.xfer2([PWR_MGMT_1, 0x80])  # device reset restores the reset values
    assert read(spi, GYRO_CONFIG, 1) == [0] and read(spi, PWR_MGMT_1, 1) == [0x41]
    spi.xfer2([WHO_AM_I, 0x55])  # read-only
    assert read(spi, WHO_AM_I, 1) == [0x12]
    spi.mode = 1  # wrong SPI mode: nothing valid comes back
    assert read(spi, WHO_AM_I, 1) == [0xFF]
    spi.close()
    with pytest.raises(OSError):
        spi.xfer2([WHO_AM_I | READ, 0])
    with pytest.raises(FileNotFoundError):
        SpiDev({}).open(0, 1)


def test_asleep_until_woken_and_full_scale() -> None:
    chip = Icm20602(Icm20602Config(gyro_bias_sigma_dps=0, scale_error_sigma=0, gyro_noise_density_dps_rthz=0))
    spi = spi_for(chip)
    chip.sample(1.0, 0, 0, 0, 0, 9.80665)
    assert counts(read(spi, GYRO_XOUT_H, 6)) == [0, 0, 0]  # PWR_MGMT_1 sleep bit set at reset
    spi.xfer2([PWR_MGMT_1, 0x01])
    chip.sample(1.0, 0, 0, 0, 0, 9.80665)
    assert counts(read(spi, GYRO_XOUT_H, 2)) == [round(math.degrees(1.0) * 131.0)]  # 250 dps range
    spi.xfer2([GYRO_CONFIG, 0x18])
    for _ in range(50):
        chip.sample(1.0, 0, 0, 0, 0, 9.80665)
    assert counts(read(spi, GYRO_XOUT_H, 2)) == [round(math.degrees(1.0) * 16.4)]
    for _ in range(50):
        chip.sample(100.0, 0, 0, 0, 0, 9.80665)  # 5730 dps: beyond 2000 dps the output saturates
    assert counts(read(spi, GYRO_XOUT_H, 2)) == [32767]
    spi.xfer2([ACCEL_CONFIG, 0x18])
    for _ in range(50):
        chip.sample(0, 0, 0, 0, 0, 9.80665)
    assert abs(counts(read(spi, 0x3B, 6))[2] - 2048) < 60  # 1 g at 16 g full scale, within bias


def test_register_reads_match_sim_rates_within_noise() -> None:
    sim = Sim(SimConfig(dt_s=0.0005))
    sim.reset(Start(position_m=(0.0, 0.0, 1.2), body_rates_rps=(0.5, -0.3, 1.0)))
    chip = Icm20602(Icm20602Config(seed=3))
    spi = spi_for(chip)
    spi.xfer2([PWR_MGMT_1, 0x01])
    spi.xfer2([GYRO_CONFIG, 0x18])
    spi.xfer2([ACCEL_CONFIG, 0x18])
    truth = imu_truth_reader(sim)
    s = sim.state()
    assert truth() == pytest.approx((*s.body_rates_rps, *s.specific_force_mps2), abs=1e-12)
    err = [[], [], []]
    for _ in range(400):
        t = truth()
        chip.sample(*t)
        got = counts(read(spi, GYRO_XOUT_H, 6))
        for i in range(3):
            expect = math.degrees(t[i]) * (1 + chip.scale_error[i]) + chip.gyro_bias_dps[i]
            err[i].append(got[i] / 16.4 - expect)
        sim.step((0.0, 0.0, 0.0, 0.0))
    sigma = 0.004 * math.sqrt(math.pi / 2 * 250.0)  # noise density over the 250 Hz DLPF's noise bandwidth
    for e in err:
        # The DLPF lags the (slowly changing) truth a little; the spread is noise plus one count of quantisation.
        assert abs(statistics.mean(e)) < 0.1
        assert statistics.stdev(e) < 3 * sigma + 1 / 16.4


def test_same_seed_same_chip() -> None:
    def run(seed: int) -> bytes:
        chip = Icm20602(Icm20602Config(seed=seed))
        chip.transfer([PWR_MGMT_1, 0x01])
        for i in range(100):
            chip.sample(0.01 * i, 0.0, 0.0, 0.0, 0.0, 9.8)
        return bytes(chip.regs)

    assert run(7) == run(7)
    assert run(7) != run(8)
