"""A flight as a rerun recording (.rrd): open it with `rerun FILE.rrd` to replay it.

What it holds, on the timeline `flight_time` (seconds from the start of the flight):
  world/cage            the cage's walls as a box, and the 1.2 m foil band
  world/drone           the drone's pose (a transform with its body axes) and a trail of where it has been
  world/goal            the goal (the pose to hover at) and its 30 cm success ball
  world/lidar           the ToF sensors' rays as they saw them at each 72 ms step (LiDAR configurations)
  commands/*            the four normalised channels flown (roll, pitch, yaw, throttle)
  error/*               position error (m) and yaw error (deg) against the goal
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr

from harness.cage import CageConfig

CHANNELS = ("roll", "pitch", "yaw", "throttle")


class FlightRecording:
    def __init__(self, name: str, cage: CageConfig | None = None, success_radius_m: float = 0.30) -> None:
        self.rec = rr.RecordingStream("flyhil", recording_id=name)
        self.rec.set_time("flight_time", duration=0.0)
        cage = cage or CageConfig()
        (x0, x1), (y0, y1), (_, z1) = cage.bounds
        self.rec.log("world/cage", rr.Boxes3D(centers=[[0, 0, z1 / 2]], half_sizes=[[x1, y1, z1 / 2]]), static=True)
        foil = cage.foil_top_m
        self.rec.log("world/cage/foil", rr.LineStrips3D([[[x0, y0, foil], [x1, y0, foil], [x1, y1, foil],
                                                          [x0, y1, foil], [x0, y0, foil]]]), static=True)  # fmt: skip
        self.success_radius_m = success_radius_m
        self._trail: list[list[float]] = []
        self._goal_logged = False

    def log_step(self, t: float, state, record, ring, goal: np.ndarray, window) -> None:
        rec = self.rec
        rec.set_time("flight_time", duration=float(t))
        w, x, y, z = state.quaternion
        pose = rr.Transform3D(translation=state.position_m, quaternion=rr.Quaternion(xyzw=[x, y, z, w]))
        rec.log("world/drone", pose)
        rec.log("world/drone/body", rr.Arrows3D(vectors=[[0.15, 0, 0], [0, 0.15, 0], [0, 0, 0.15]],
                                                colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]))  # fmt: skip
        self._trail.append(list(state.position_m))
        rec.log("world/trail", rr.LineStrips3D([self._trail]))
        if not self._goal_logged:
            rec.log("world/goal", rr.Points3D([goal[:3]], radii=[self.success_radius_m], colors=[[255, 64, 64]]),
                    static=True)  # fmt: skip
            self._goal_logged = True
        if ring is not None and "lidar" in window.samples:
            ranges = window.samples["lidar"][-1]
            origins, vectors = [], []
            for i, r in enumerate(ranges):
                origin, axis = ring.sensor_pose(i)
                origins.append(origin)
                vectors.append(axis * (r if math.isfinite(r) else 0.0))
            rec.log("world/lidar", rr.Arrows3D(origins=origins, vectors=vectors, colors=[[255, 200, 0]]))
        for name, value in zip(CHANNELS, record.actions[0], strict=True):
            rec.log(f"commands/{name}", rr.Scalars(float(value)))
        err = float(np.linalg.norm(np.asarray(state.position_m) - goal[:3]))
        goal_yaw = 2 * math.atan2(goal[6], goal[3])
        yaw_err = abs((state.rpy_rad[2] - goal_yaw + math.pi) % (2 * math.pi) - math.pi)
        rec.log("error/position_m", rr.Scalars(err))
        rec.log("error/yaw_deg", rr.Scalars(math.degrees(yaw_err)))

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.rec.save(str(path))
