"""The drone's electronics on the simulated airframe: ICM-20602 on SPI, the FC, its motors, in lockstep with the sim.

One `step()` is one sim step and one PID loop (2 kHz): the chip samples the sim's truth, the FC reads it over
SPI, runs, and its motor outputs drive the next physics step.
"""

from __future__ import annotations

import time

from harness.fc.betaflight import PID_LOOP_US, Battery, FlightController, SerialPort
from harness.fc.config import FcConfig
from harness.fc.settings import Eeprom
from harness.imu.icm20602 import Icm20602, Icm20602Config, SpiDev, imu_truth_reader
from harness.sim import Sim


class Board:
    """`eeprom`: where the FC's saved settings live. Settings found there at boot replace those of `fc_config`
    (which stays the base for anything the eeprom does not hold), as a real board boots from its eeprom."""

    def __init__(self, sim: Sim, fc_config: FcConfig | None = None, imu_config: Icm20602Config | None = None,
                 port: SerialPort | None = None, eeprom: Eeprom | None = None) -> None:  # fmt: skip
        if abs(sim.config.dt_s - PID_LOOP_US * 1e-6) > 1e-12:
            raise ValueError(f"the FC runs its PID loop at 2 kHz: the sim's dt_s must be 0.0005, not {sim.config.dt_s}")
        self.sim = sim
        self.imu = Icm20602(imu_config, sample_rate_hz=1e6 / PID_LOOP_US)
        self._truth = imu_truth_reader(sim)
        self._spi = SpiDev({(0, 0): self.imu})
        self._base_config = fc_config or FcConfig()
        self.eeprom = eeprom if eeprom is not None else Eeprom()
        self._boot_offset_us = 0  # FC time before the last reboot, so that the board's clock runs on
        self.reboots = 0
        self.fc = self._boot(port, strict=True)

    def _boot(self, port: SerialPort | None, strict: bool) -> FlightController:
        saved = self.eeprom.load()
        config = self._base_config
        if saved is not None:
            try:
                config = saved.to_fc_config(self._base_config)
            except ValueError:
                if strict:
                    raise
                # A saved combination this FC cannot fly (3.5.7 would fix it up): fly the base, keep the settings.
        fc = FlightController(config, self._spi, self._battery, port, settings=saved, eeprom=self.eeprom)
        fc.on_reboot = self._reboot
        return fc

    def _reboot(self) -> None:
        old = self.fc
        self._boot_offset_us += old.time_us + PID_LOOP_US
        self.reboots += 1
        self.fc = self._boot(old.port, strict=False)

    def _battery(self) -> Battery:
        s = self.sim.state()
        return Battery(s.battery_voltage_v, s.battery_current_a, s.charge_used_ah * 1000.0)

    @property
    def time_s(self) -> float:
        """The FC's clock (its time since boot), which also clocks an in-process LinkPipe."""
        return (self._boot_offset_us + self.fc.time_us) * 1e-6

    def step(self) -> None:
        self.imu.sample(*self._truth())
        self.sim.step(self.fc.step())

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 1e6 / PID_LOOP_US)):
            self.step()

    def run_realtime(self, batch_s: float = 0.01) -> None:
        """Fly in wall-clock time until interrupted, catching up in batches if the host lags."""
        steps = round(batch_s * 1e6 / PID_LOOP_US)
        start = time.monotonic()
        done = 0
        while True:
            for _ in range(steps):
                self.step()
            done += steps
            delay = start + done * PID_LOOP_US * 1e-6 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
