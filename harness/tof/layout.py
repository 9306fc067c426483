"""The sensors' mount poses on the frame, from airframes/<name>.toml (see flyhil_quad_tof.toml)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass

from harness.paths import data_dir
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


def load_layout(name: str = "flyhil_quad_tof") -> TofLayout:
    path = data_dir("airframes") / f"{name}.toml"
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    unknown = set(raw) - {"sensors"}
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; known: ['sensors']")
    mounts = tuple(from_dict(TofMount, s, f"{path} sensors[{i}]") for i, s in enumerate(raw.get("sensors", [])))
    return TofLayout(mounts)
