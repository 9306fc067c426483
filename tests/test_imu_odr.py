"""The ICM-20602's output data rate follows CONFIG and SMPLRT_DIV: with DLPF_CFG 1..6 the data registers and
DATA_RDY update at 1 kHz / (1 + SMPLRT_DIV); with DLPF_CFG 0 or 7 (8 kHz) or FCHOICE_B set (32 kHz) at every
2 kHz sample read here (facts: ../shared/reference/sensors.md, the datasheet's register descriptions)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.imu.icm20602 import (
    CONFIG,
    GYRO_CONFIG,
    GYRO_XOUT_H,
    INT_STATUS,
    PWR_MGMT_1,
    READ,
    SMPLRT_DIV,
    Icm20602,
    SpiDev,
)

RATE_HZ = 2000.0


def updates(config: int, div: int, gyro_config: int = 0x18, seconds: float = 1.0) -> tuple[int, int]:
    """(gyro register changes, DATA_RDY sightings) over `seconds` of a rate ramp sampled at 2 kHz."""
    chip = Icm20602(sample_rate_hz=RATE_HZ)
    spi = SpiDev({(0, 0): chip})
    spi.open(0, 0)
    spi.mode = 3
    for reg, value in ((PWR_MGMT_1, 0x01), (GYRO_CONFIG, gyro_config), (SMPLRT_DIV, div), (CONFIG, config)):
        spi.xfer2([reg, value])
    changes = ready = 0
    last = None
    for k in range(round(seconds * RATE_HZ)):
        chip.sample(0.5 + 25.0 * k / RATE_HZ, 0.0, 0.0, 0.0, 0.0, 9.8)  # a steep ramp: each new output differs
        status, *gyro = spi.xfer2([INT_STATUS | READ, 0])[1:] + spi.xfer2([GYRO_XOUT_H | READ] + [0] * 6)[1:]
        ready += status & 0x01
        changes += gyro != last
        last = gyro
    return changes, ready


@settings(max_examples=25, deadline=None)
@given(dlpf=st.integers(1, 6), div=st.integers(0, 39))
def test_with_the_dlpf_on_the_output_rate_is_1_khz_over_1_plus_smplrt_div(dlpf, div):
    expected = 1000.0 / (1 + div)
    changes, ready = updates(dlpf, div)
    assert ready == pytest.approx(expected, abs=1.0)
    assert changes == pytest.approx(expected, abs=1.0)


@pytest.mark.parametrize("config, gyro_config", [(0, 0x18), (7, 0x18), (3, 0x19), (3, 0x1A)])
def test_at_8_or_32_khz_every_sample_is_new_and_smplrt_div_does_not_apply(config, gyro_config):
    changes, ready = updates(config, 9, gyro_config, seconds=0.25)
    assert ready == changes == 500
