"""The paper's 3.0 m x 3.0 m x 2.4 m flight cage, and the one frame everything in flyhil uses.

The cage frame: x east, y north, z up (ENU, as ROS's REP 103), in metres, origin on the floor at the
cage's centre, so the floor is z = 0 and the walls are at x, y = +-1.5 m. A body's attitude is the
rotation from its FLU body axes (x forward, y left, z up) to the cage frame; yaw 0 faces +x (east).

JSBSim works in a geodetic, NED/FRD world. Its planet (airframes/*/*.xml) is a non-rotating sphere, and
the cage's origin sits at latitude 0, longitude 0, sea level, where east and north are the sphere's
longitude and latitude arcs. Over a 3 m cage that is flat to within a micrometre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FT = 0.3048  # metres per foot


@dataclass(frozen=True)
class CageConfig:
    """The cage's walls, metres in the cage frame. The foil band on the walls ends at 1.2 m."""

    size_x_m: float = 3.0
    size_y_m: float = 3.0
    height_m: float = 2.4
    foil_top_m: float = 1.2

    def __post_init__(self) -> None:
        for name in ("size_x_m", "size_y_m", "height_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.5 <= value <= 50.0):
                raise ValueError(f"cage {name}={value!r} must be between 0.5 and 50 m")
        if not 0.0 <= self.foil_top_m <= self.height_m:
            raise ValueError(f"cage foil_top_m={self.foil_top_m!r} must lie between floor and ceiling")

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """((x_min, x_max), (y_min, y_max), (z_min, z_max))."""
        hx, hy = self.size_x_m / 2, self.size_y_m / 2
        return ((-hx, hx), (-hy, hy), (0.0, self.height_m))

    def contains(self, p: tuple[float, float, float] | list[float], margin: float = 0.0) -> bool:
        return all(lo - margin <= v <= hi + margin for v, (lo, hi) in zip(p, self.bounds, strict=True))


def geodetic_to_cage(lat_gc_rad: float, lon_rad: float, h_sl_ft: float, radius_ft: float) -> tuple:
    """JSBSim's geocentric latitude, longitude and height over the sphere -> cage (x, y, z) in metres."""
    r = radius_ft * FT
    return (lon_rad * r, lat_gc_rad * r, h_sl_ft * FT)


def cage_to_geodetic(x: float, y: float, z: float, radius_ft: float) -> tuple:
    """Cage (x, y, z) in metres -> (lat_gc_rad, lon_rad, h_sl_ft), the inverse of geodetic_to_cage."""
    r = radius_ft * FT
    return (y / r, x / r, z / FT)


def ned_euler_to_cage(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """JSBSim's Euler angles (FRD body in NED) -> (roll, pitch, yaw) of the FLU body in the cage frame."""
    yaw = math.pi / 2 - psi
    return (phi, -theta, math.atan2(math.sin(yaw), math.cos(yaw)))


def cage_euler_to_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in the cage frame -> JSBSim's (phi, theta, psi), psi in [0, 2 pi)."""
    return (roll, -pitch, (math.pi / 2 - yaw) % (2 * math.pi))


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX (yaw, then pitch, then roll) Euler angles -> unit quaternion (w, x, y, z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Unit quaternion (w, x, y, z) -> ZYX Euler angles (roll, pitch, yaw)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)
