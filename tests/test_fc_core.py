"""The FC's and the IMU's compiled hot paths (_loop.c, _sample.c): bad input is refused by name, rates are sane."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.fc._loop import Core
from harness.fc.betaflight import Battery, FlightController, apply_betaflight_rates
from harness.fc.config import FcConfig
from harness.imu._sample import Sampler
from harness.imu.icm20602 import Icm20602, SpiDev


def test_core_names_a_missing_or_unknown_constant() -> None:
    with pytest.raises(TypeError, match="missing constant dt"):
        Core(k_gyro1=0.1)
    with pytest.raises(TypeError, match="unknown constant k_gyro3"):
        Core(k_gyro3=0.1)


def flight_controller() -> FlightController:
    return FlightController(FcConfig(), SpiDev({(0, 0): Icm20602()}), battery=lambda: Battery(16.8, 0.0, 0.0))


def test_core_refuses_a_short_spi_read() -> None:
    core = flight_controller()._core
    with pytest.raises(ValueError, match="7-byte list"):
        core.gyro([0, 1, 2])
    with pytest.raises(ValueError, match="7-byte list"):
        core.acc(b"\x00" * 7, 0)  # bytes, not the list py-spidev returns


def test_sampler_refuses_noise_that_is_not_rows_of_six_doubles() -> None:
    s = Sampler((1.0,) * 6, (0.0,) * 6, 0x43, 0x3B, 0x3A)
    with pytest.raises(ValueError, match="float64"):
        s.set_noise(np.zeros((4, 6), dtype=np.float32))
    with pytest.raises(ValueError, match="rows of 6"):
        s.set_noise(np.zeros((4, 5)))
    with pytest.raises(ValueError, match="register address"):
        Sampler((1.0,) * 6, (0.0,) * 6, 127, 0x3B, 0x3A)


def test_sampler_writes_nothing_without_noise_left() -> None:
    s = Sampler((1.0,) * 6, (0.0,) * 6, 0x43, 0x3B, 0x3A)
    s.configure(1.0, 1.0, 0.0, 0.0, 16.4, 2048.0, 1)
    regs = bytearray(128)
    assert s.sample(regs, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0) is False
    assert regs == bytearray(128)
    s.set_noise(np.zeros((1, 6)))
    assert s.sample(regs, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0) is True
    assert int.from_bytes(regs[0x43:0x45], "big", signed=True) == 16  # 1 dps at 16.4 LSB/dps, rounded
    assert regs[0x3A] & 0x01  # DATA_RDY_INT


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.sampled_from([(100, 0, 70), (100, 20, 70), (250, 50, 0)]))
def test_rates_are_odd_monotone_and_limited(a: float, b: float, rates: tuple[int, int, int]) -> None:
    rc_rate, expo, super_rate = rates
    ra, rb = apply_betaflight_rates(a, rc_rate, expo, super_rate), apply_betaflight_rates(b, rc_rate, expo, super_rate)
    assert apply_betaflight_rates(-a, rc_rate, expo, super_rate) == -ra
    assert abs(ra) <= 1998.0  # Betaflight's SETPOINT_RATE_LIMIT
    if a <= b:
        assert ra <= rb
