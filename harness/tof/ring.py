"""The drone's ring of VL53L1X sensors: 24 emulated parts on one I2C bus, each behind its XSHUT line,
looking out from the pose the simulation gives the body.

The harness calls `update(state)` as the simulation steps: that sets the body pose the optics use and moves
the bus clock to the state's time, so every ranging that ends by then is measured from that pose. Drivers
see only the bus and the XSHUT lines.

The bus clock never runs back: if bus work ran ahead of the simulation (a sensor bring-up before the flight
starts at t = 0), rangings end on the bus clock and use the latest pose until the simulation catches up.
"""

from __future__ import annotations

import numpy as np

from harness.cage import CageConfig
from harness.i2c import EmulatedLines, I2CBus
from harness.sim import Pose, SimState
from harness.tof.layout import TofLayout, load_layout
from harness.tof.model import Scene, TofModelConfig, cone_fan, range_once, roi_fan, sensor_basis
from harness.tof.vl53l1x import VL53L1X, Ranging, RangingSetup


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


class TofRing:
    """All sensors of `layout` on `bus`, their XSHUT pins on `lines`. Deterministic given `seed`."""

    def __init__(
        self,
        bus: I2CBus,
        lines: EmulatedLines,
        layout: TofLayout | None = None,
        config: TofModelConfig | None = None,
        cage: CageConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.layout = layout or load_layout()
        self.config = config or TofModelConfig()
        self.scene = Scene(cage or CageConfig(), self.config)
        self._bus = bus
        self._fan = cone_fan(self.config.fov_deg)
        self._fans = {(16, 16): self._fan}  # per ROI a ranging latched
        self._mount_pos = np.array([m.position_m for m in self.layout.sensors])
        self._mount_dir = np.array([m.direction for m in self.layout.sensors])
        self._rngs = [np.random.default_rng([seed, i]) for i in range(len(self.layout.sensors))]
        self.offsets_mm = [rng.normal(0.0, self.config.offset_sigma_mm) for rng in self._rngs]
        self._position: tuple[float, float, float] = (0.0, 0.0, 1.0)
        self._quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self._rotation: np.ndarray | None = None  # of _quaternion, made when a ranging needs it
        self.sensors: list[VL53L1X] = []
        for i, mount in enumerate(self.layout.sensors):
            dev = VL53L1X(measure=lambda setup, i=i: self._range(i, setup))
            self.sensors.append(dev)
            bus.attach(dev)
            lines.connect(mount.xshut_line, dev.set_xshut)

    def set_pose(self, position_m: tuple[float, float, float], quaternion: tuple[float, float, float, float]) -> None:
        """The body pose in the cage frame (quaternion w, x, y, z: FLU body -> cage)."""
        # Called every physics step; most steps end no ranging, so the matrix waits until one does.
        self._position = position_m
        self._quaternion = quaternion
        self._rotation = None

    def update(self, state: SimState | Pose) -> None:
        self.set_pose(state.position_m, state.quaternion)
        self._bus.advance_to(state.t_s)

    def sensor_pose(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Sensor i's position and boresight in the cage frame, at the current body pose."""
        if self._rotation is None:
            self._rotation = quat_to_matrix(self._quaternion)
        rot = self._rotation
        return np.asarray(self._position, dtype=float) + rot @ self._mount_pos[i], rot @ self._mount_dir[i]

    def rays(self, i: int, roi: tuple[int, int] = (16, 16)) -> tuple[np.ndarray, np.ndarray]:
        """Sensor i's origin and its fan of ray directions in the cage frame, for a receiving ROI."""
        origin, axis = self.sensor_pose(i)
        fan = self._fans.get(roi)
        if fan is None:
            fan = self._fans[roi] = roi_fan(self.config.fov_deg, roi)
        return origin, fan @ sensor_basis(axis)

    def _range(self, i: int, setup: RangingSetup) -> Ranging:
        origin, dirs = self.rays(i, setup.roi)
        return range_once(self.scene, origin, dirs, setup, self.offsets_mm[i], self._rngs[i])
