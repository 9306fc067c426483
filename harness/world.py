"""The world side in one object: the airframe in its cage, the flight controller with its IMU, the ToF ring on
its I2C bus, and the motion capture, stepped together at the FC's 2 kHz.

The onboard stack meets it only at device endpoints (`endpoints()`): the FC's UART as a byte link clocked
at 115200 baud, the I2C bus with smbus2's API and the XSHUT lines, and a UDP port on loopback that receives
MAVLink. `LockstepClock` is the onboard loop's clock in the harness: waiting for time t steps the world to t,
as fast as the CPU allows.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from harness.airframe import Overrides
from harness.fc.betaflight import SerialPort
from harness.fc.board import Board
from harness.fc.config import FcConfig
from harness.fc.transport import LinkPipe
from harness.i2c.bus import I2CBus, I2CBusConfig
from harness.i2c.gpio import EmulatedLines
from harness.imu.icm20602 import Icm20602Config
from harness.mocap.stream import MocapConfig, MocapStream, UdpSender
from harness.sim import Pose, Sim, SimConfig, Start
from harness.tof.model import TofModelConfig
from harness.tof.ring import TofRing
from learner.onboard.devices import EmulatedEndpoints

SENSOR_EVERY = 2  # sensors see the sim state every 1 ms: mocap frames are 8.3 ms apart, rangings 50 ms long


@dataclass(frozen=True)
class WorldConfig:
    """[world]: every device's config; `seed` seeds them all (the IMU, the ToF noise, the mocap noise)."""

    sim: SimConfig = field(default_factory=SimConfig)
    fc: FcConfig = field(default_factory=FcConfig)
    imu: Icm20602Config = field(default_factory=Icm20602Config)
    i2c: I2CBusConfig = field(default_factory=I2CBusConfig)
    tof: TofModelConfig = field(default_factory=TofModelConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    tof_enabled: bool = True  # the ring costs ray casts; configurations without LiDAR may leave it off


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class World:
    def __init__(self, config: WorldConfig | None = None, start: Start | None = None, seed: int = 0,
                 mocap_port: int | None = None, fc_port: SerialPort | None = None,
                 overrides: Overrides | None = None, board: Callable[..., Board] | None = None) -> None:  # fmt: skip
        """fc_port: the FC's UART as a pty or TCP port for an onboard stack in another process; by default an
        in-process pipe clocked by the sim (`endpoints().serial`). overrides: this flight's airframe changes,
        applied before the devices are built (an inertia change reloads the JSBSim model). board: makes the FC
        board from (sim, fc config, imu config), by default the emulated Board (harness/fc_sitl: the SITL's)."""
        c = config or WorldConfig()
        self.config = c
        self.sim = Sim(c.sim)
        self.sim.reset(start or Start(), overrides)
        self.board = (board or Board)(self.sim, c.fc, replace(c.imu, seed=seed))
        self.pipe = LinkPipe(lambda: self.board.time_s, c.fc.baudrate) if fc_port is None else None
        self.board.fc.port = self.pipe.fc_port if fc_port is None else fc_port
        self.bus = I2CBus(c.i2c)
        self.lines = EmulatedLines(self.bus, 24)
        self.ring = TofRing(self.bus, self.lines, config=c.tof, cage=c.sim.cage, seed=seed) if c.tof_enabled else None
        self.mocap_port = mocap_port or _free_udp_port()
        self._udp = UdpSender("127.0.0.1", self.mocap_port)
        self.mocap = MocapStream(self._udp, replace(c.mocap, seed=seed))
        self._k = 0
        # Called at the start of every 2 kHz step, before the FC and the physics (fault injection, wind).
        self.before_step: list[Callable[[], None]] = []

    @property
    def time_s(self) -> float:
        return self.board.time_s

    def set_marker(self, position_m, quaternion=(1.0, 0.0, 0.0, 0.0)) -> None:
        self.mocap.set_marker(tuple(position_m), tuple(quaternion))

    def step(self) -> None:
        self._step(0)

    def _step(self, steps_after: int) -> None:
        """One 2 kHz step, with `steps_after` more to follow at once (run_until's): nothing outside the world
        can look at the ring between them."""
        if self.ring is not None:
            # The sim moves on from the ring's last pose: keep it where the next sensor update comes after
            # the steps taken at once (anyone may ask for it then), or a hook runs first.
            next_update = SENSOR_EVERY - self._k % SENSOR_EVERY
            self.ring.moving(bool(self.before_step) or next_update > steps_after + 1)
        for hook in self.before_step:
            hook()
        self.board.step()
        self._k += 1
        # The ring moves its bus clock every 1 ms and reads the pose only when a ranging ends (or when it is
        # asked, until the next step); the mocap needs one only when a frame is due for capture or sending.
        if self._k % SENSOR_EVERY == 0:
            t = self.sim.time_s
            pose = self.sim.pose if self.ring is None else _OncePerStep(self.sim)  # read once if both need it
            if self.ring is not None:
                self.ring.advance(t, pose)
            if self.mocap.due(t):
                self.mocap.update(pose())

    def run_until(self, t_s: float) -> None:
        dt = self.sim.config.dt_s
        n = math.ceil((t_s - self.time_s) / dt - 1e-9)
        for k in range(max(0, n)):
            self._step(n - 1 - k)

    def run_realtime(self, seconds: float, batch_s: float = 0.009) -> float:
        """Step in wall-clock time for `seconds`, catching up in batches if the host lags. Returns the worst lag."""
        start_wall, start_sim = time.monotonic(), self.time_s
        worst = 0.0
        while self.time_s - start_sim < seconds:
            self.run_until(self.time_s + batch_s)
            ahead = (self.time_s - start_sim) - (time.monotonic() - start_wall)
            if ahead > 0:
                time.sleep(ahead)
            worst = max(worst, -ahead)
        return worst

    def endpoints(self) -> EmulatedEndpoints:
        return EmulatedEndpoints(
            serial=self.pipe,
            i2c=self.bus if self.ring is not None else None,
            xshut=self.lines if self.ring is not None else None,
            mocap_port=self.mocap_port,
            sleep=self.bus.sleep,
        )

    def close(self) -> None:
        self._udp.close()
        if hasattr(self.board, "close"):
            self.board.close()


class _OncePerStep:
    """The sim's pose at this step, read at most once however many devices ask."""

    __slots__ = ("pose", "sim")

    def __init__(self, sim: Sim) -> None:
        self.sim = sim
        self.pose: Pose | None = None

    def __call__(self) -> Pose:
        if self.pose is None:
            self.pose = self.sim.pose()
        return self.pose


class LockstepClock:
    """The onboard loop's clock in the harness: waiting steps the world."""

    def __init__(self, world: World) -> None:
        self.world = world

    def now(self) -> float:
        return self.world.time_s

    def wait_until(self, t: float) -> None:
        self.world.run_until(t)
