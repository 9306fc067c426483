"""The ToF sensors' mount poses on the frame, read from a TOML file (airframes/flyhil_quad_tof.toml).

Both sides need them: the harness casts each sensor's rays from its mount, and the onboard code boots the
sensors by their XSHUT lines and turns ranges into a velocity estimate by the directions they face. On the
drone the device config names the file; the harness finds it by airframe name (harness/tof/layout.py).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from learner.config import from_dict


@dataclass(frozen=True)
class TofMount:
    """One sensor: where it sits and where it looks, body FLU, and the XSHUT line that powers it."""

    name: str
    position_m: tuple[float, float, float]
    direction: tuple[float, float, float]
    xshut_line: int

    def __post_init__(self) -> None:
        n = math.hypot(*self.direction)
        if not (math.isfinite(n) and n > 1e-9):
            raise ValueError(f"sensor {self.name}: direction {self.direction} has no length")
        object.__setattr__(self, "direction", tuple(c / n for c in self.direction))


@dataclass(frozen=True)
class TofLayout:
    sensors: tuple[TofMount, ...]

    def __post_init__(self) -> None:
        lines = [m.xshut_line for m in self.sensors]
        if len(set(lines)) != len(lines) or len({m.name for m in self.sensors}) != len(lines):
            raise ValueError("every sensor needs its own name and its own XSHUT line")


def read_layout(path: str | Path) -> TofLayout:
    """The layout in the TOML file at `path`: a `[[sensors]]` array of TofMount tables."""
    path = Path(path)
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    unknown = set(raw) - {"sensors"}
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; known: ['sensors']")
    mounts = tuple(from_dict(TofMount, s, f"{path} sensors[{i}]") for i, s in enumerate(raw.get("sensors", [])))
    return TofLayout(mounts)
