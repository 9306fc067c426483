"""Where the onboard code finds its devices: a typed config (learner/configs/drone.toml for the real drone)
naming each endpoint, and the code that opens them.

Endpoints: the FC is a serial device path (/dev/ttyAMA0, a pty), "tcp:HOST:PORT", or "emulated"; the ToF
ring is an I2C bus path (/dev/i2c-1) with BCM pins for its XSHUT lines, "tcp:HOST:PORT" (a bus served by
another process, with its XSHUT lines on the same connection: learner/onboard/drivers/i2c_link.py), or
"emulated"; the mocap is
"udp:HOST:PORT" or "emulated". "emulated" endpoints are objects the harness hands over (EmulatedEndpoints),
which offer the same APIs as the real ones: a byte link, an smbus2-like bus, output lines, a UDP port.
Building the plan never opens anything; `open_devices` does.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learner.config import from_toml
from learner.onboard.drivers.mocap_receiver import MocapReceiver
from learner.onboard.drivers.msp_client import PySerialLink, SerialLink
from learner.onboard.drivers.vl53l1x import DISTANCE_MODE, TIMING_BUDGET_MS, check_ranging
from learner.paths import CONFIG_DIR, data_dir
from learner.timing import STEP_MS


@dataclass(frozen=True)
class FcEndpoint:
    endpoint: str = "emulated"
    baudrate: int = 115200


@dataclass(frozen=True)
class TofEndpoint:
    bus: str = "emulated"
    xshut_pins: tuple[int, ...] = ()
    layout: str = "flyhil_quad_tof.toml"
    distance_mode: str = DISTANCE_MODE  # "short" or "long"
    timing_budget_ms: int = TIMING_BUDGET_MS  # one of the driver's TIMING_BUDGETS for the mode
    period_ms: int = STEP_MS  # inter-measurement period: one reading per model step


@dataclass(frozen=True)
class MocapEndpoint:
    endpoint: str = "emulated"


@dataclass(frozen=True)
class DeviceConfig:
    fc: FcEndpoint = field(default_factory=FcEndpoint)
    tof: TofEndpoint = field(default_factory=TofEndpoint)
    mocap: MocapEndpoint = field(default_factory=MocapEndpoint)

    def __post_init__(self) -> None:
        if self.tof.bus.startswith("tcp:"):
            _host_port(self.tof.bus, "tof.bus")
        elif self.tof.bus != "emulated" and len(self.tof.xshut_pins) != 24:
            raise ValueError(f"tof.xshut_pins: 24 GPIO pins needed for a real bus, got {len(self.tof.xshut_pins)}")
        try:
            check_ranging(self.tof.distance_mode, self.tof.timing_budget_ms, self.tof.period_ms)
        except ValueError as e:
            raise ValueError(f"tof.{e}") from None
        for name, ep in (("fc.endpoint", self.fc.endpoint), ("mocap.endpoint", self.mocap.endpoint)):
            if ep.startswith(("tcp:", "udp:")):
                _host_port(ep, name)


def load_device_config(path: str | Path = CONFIG_DIR / "drone.toml") -> DeviceConfig:
    return from_toml(DeviceConfig, path)


def _host_port(endpoint: str, name: str) -> tuple[str, int]:
    try:
        _, host, port = endpoint.split(":")
        return host, int(port)
    except ValueError as e:
        raise ValueError(f"{name}={endpoint!r}: expected 'tcp:HOST:PORT' or 'udp:HOST:PORT'") from e


@dataclass
class EmulatedEndpoints:
    """What the harness supplies for "emulated" endpoints."""

    serial: SerialLink | None = None
    i2c: Any = None  # smbus2.SMBus-compatible
    xshut: Any = None  # learner.onboard.gpio.OutputLines
    mocap_port: int | None = None  # UDP port on 127.0.0.1 the harness sends MAVLink to
    sleep: Any = None  # the bus's own wait, for drivers that must pause


class TcpLink:
    """A byte link over TCP, for an FC served the way Betaflight's SITL serves MSP (port 5761)."""

    def __init__(self, host: str, port: int) -> None:
        self._sock = socket.create_connection((host, port), timeout=5.0)
        self._sock.setblocking(False)

    def write(self, data: bytes) -> None:
        self._sock.sendall(data)

    def read(self) -> bytes:
        try:
            data = self._sock.recv(4096)
        except BlockingIOError:
            return b""
        if not data:
            raise ConnectionError("the flight controller closed the TCP link")
        return data

    def close(self) -> None:
        self._sock.close()


class GpiozeroLines:
    """XSHUT lines on the Pi's GPIO through gpiozero (installed on Raspberry Pi OS; imported only here)."""

    def __init__(self, pins: tuple[int, ...]) -> None:
        import gpiozero

        self._outputs = [gpiozero.DigitalOutputDevice(p, initial_value=False) for p in pins]

    def write(self, line: int, high: bool) -> None:
        self._outputs[line].value = high


@dataclass
class Devices:
    fc: SerialLink
    mocap: MocapReceiver
    i2c: Any = None
    xshut: Any = None
    sleep: Any = None
    tof_layout: Path | None = None
    tof_ranging: TofEndpoint = field(default_factory=TofEndpoint)  # its distance mode, budget and period


def open_fc(ep: FcEndpoint, emulated: EmulatedEndpoints | None) -> SerialLink:
    if ep.endpoint == "emulated":
        if emulated is None or emulated.serial is None:
            raise ValueError("fc.endpoint is 'emulated' but no emulated serial link was supplied")
        return emulated.serial
    if ep.endpoint.startswith("tcp:"):
        return TcpLink(*_host_port(ep.endpoint, "fc.endpoint"))
    return PySerialLink(ep.endpoint, ep.baudrate)


def open_mocap(ep: MocapEndpoint, emulated: EmulatedEndpoints | None) -> MocapReceiver:
    if ep.endpoint == "emulated":
        if emulated is None or emulated.mocap_port is None:
            raise ValueError("mocap.endpoint is 'emulated' but no emulated mocap port was supplied")
        return MocapReceiver("127.0.0.1", emulated.mocap_port)
    return MocapReceiver(*_host_port(ep.endpoint, "mocap.endpoint"))


def open_devices(cfg: DeviceConfig, emulated: EmulatedEndpoints | None = None, tof: bool = True) -> Devices:
    """Open every endpoint of `cfg` (the ToF ring only when `tof`); errors name the endpoint that failed."""
    fc = open_fc(cfg.fc, emulated)
    mocap = open_mocap(cfg.mocap, emulated)
    devices = Devices(fc=fc, mocap=mocap)
    if tof:
        if cfg.tof.bus == "emulated":
            if emulated is None or emulated.i2c is None or emulated.xshut is None:
                raise ValueError("tof.bus is 'emulated' but no emulated I2C bus and XSHUT lines were supplied")
            devices.i2c, devices.xshut, devices.sleep = emulated.i2c, emulated.xshut, emulated.sleep
        elif cfg.tof.bus.startswith("tcp:"):
            import time

            from learner.onboard.drivers.i2c_link import I2cLink

            devices.i2c = I2cLink(*_host_port(cfg.tof.bus, "tof.bus"))
            devices.xshut = devices.i2c.lines()
            devices.sleep = time.sleep
        else:
            import time

            import smbus2

            devices.i2c = smbus2.SMBus(cfg.tof.bus)
            devices.xshut = GpiozeroLines(cfg.tof.xshut_pins)
            devices.sleep = time.sleep
        devices.tof_layout = layout_path(cfg.tof.layout)
        devices.tof_ranging = cfg.tof
    return devices


def layout_path(layout: str) -> Path:
    """An absolute path as given; a bare name from the airframes folder."""
    path = Path(layout)
    return path if path.is_absolute() else data_dir("airframes") / path
