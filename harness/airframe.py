"""The airframe's typed config (airframes/<name>.toml) and the mass properties of its component breakdown.

The JSBSim model (airframes/<name>/<name>.xml) holds the physics constants; this module holds what the
Python side needs: the model's name, the component breakdown its inertia was computed from, and the
per-episode overrides with their physical ranges.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from harness.paths import data_dir

SHAPES = ("point", "box", "ring", "quad_points")


@dataclass(frozen=True)
class Component:
    """One part of the airframe, in the body frame (x forward, y left, z up; metres from the frame centre)."""

    name: str
    mass_kg: float
    shape: str
    position_m: tuple[float, float, float]
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"component {self.name!r}: shape {self.shape!r} is not one of {SHAPES}")
        if not (self.mass_kg > 0 and math.isfinite(self.mass_kg)):
            raise ValueError(f"component {self.name!r}: mass_kg {self.mass_kg!r} must be positive")

    def points(self) -> list[tuple[float, np.ndarray]]:
        """(mass, position) of the point masses this component is made of."""
        p = np.asarray(self.position_m, dtype=float)
        if self.shape == "quad_points":
            signs = [(1, 1), (1, -1), (-1, 1), (-1, -1)]
            return [(self.mass_kg / 4, p * np.array([sx, sy, 1.0])) for sx, sy in signs]
        return [(self.mass_kg, p)]

    def own_inertia(self) -> np.ndarray:
        """Inertia of each point's own shape about its own centre, kg m^2 (diagonal)."""
        lx, ly, lz = self.size_m
        m = self.mass_kg
        if self.shape == "box":
            return np.diag([m * (ly**2 + lz**2), m * (lx**2 + lz**2), m * (lx**2 + ly**2)]) / 12
        if self.shape == "ring":  # thin horizontal ring of radius lx
            return np.diag([m * lx**2 / 2, m * lx**2 / 2, m * lx**2])
        return np.zeros((3, 3))


@dataclass(frozen=True)
class MassProperties:
    mass_kg: float
    cg_m: np.ndarray  # body frame FLU
    inertia_kgm2: np.ndarray  # 3x3 about cg_m, body FLU axes


def mass_properties(components: list[Component]) -> MassProperties:
    """Total mass, centre of gravity and inertia about it, by the parallel-axis theorem."""
    pts = [(m, p) for c in components for m, p in c.points()]
    mass = sum(m for m, _ in pts)
    cg = sum(m * p for m, p in pts) / mass
    inertia = sum((c.own_inertia() for c in components), np.zeros((3, 3)))
    for m, p in pts:
        d = p - cg
        inertia = inertia + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return MassProperties(mass, cg, inertia)


@dataclass(frozen=True)
class Overrides:
    """Per-episode changes to the airframe, for randomisation. None keeps the airframe file's value.

    mass_kg: total take-off mass; the difference to nominal sits at the centre of gravity as payload.
    payload_offset_m: where that payload sits (body FLU, from the nominal CG), which shifts the CoM.
    inertia_kgm2: principal inertia (Ixx, Iyy, Izz) about the CG; changing it reloads the model (~ms).
    thrust_scale: multiplies the rotor thrust constant kT (a damaged or different prop).
    soc: battery state of charge at the start, 0..1.
    motor_tau_s: first-order motor time constant.
    """

    mass_kg: float | None = None
    payload_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia_kgm2: tuple[float, float, float] | None = None
    thrust_scale: float | None = None
    soc: float | None = None
    motor_tau_s: float | None = None

    # Physical ranges a value must lie in: wide enough for any sane randomisation of this airframe.
    RANGES = {  # noqa: RUF012 - a class constant, not a field
        "mass_kg": (0.3, 3.0),
        "thrust_scale": (0.05, 2.0),
        "soc": (0.0, 1.0),
        "motor_tau_s": (0.002, 0.5),
    }

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None or f.name not in self.RANGES:
                continue
            lo, hi = self.RANGES[f.name]
            if not (isinstance(value, int | float) and lo <= value <= hi):
                raise ValueError(f"override {f.name}={value!r} is outside its physical range [{lo}, {hi}]")
        if any(not (math.isfinite(v) and abs(v) <= 0.3) for v in self.payload_offset_m):
            raise ValueError(f"override payload_offset_m={self.payload_offset_m!r}: each axis within 0.3 m")
        if self.inertia_kgm2 is not None:
            i = self.inertia_kgm2
            positive = all(math.isfinite(v) and 1e-5 <= v <= 0.1 for v in i)
            # A rigid body's principal moments obey the triangle inequality.
            if not (positive and i[0] + i[1] >= i[2] and i[1] + i[2] >= i[0] and i[0] + i[2] >= i[1]):
                raise ValueError(f"override inertia_kgm2={i!r} is not a rigid body's (1e-5..0.1, triangle)")


@dataclass(frozen=True)
class AirframeConfig:
    """airframes/<name>.toml."""

    name: str
    jsbsim_model: str
    battery_component: str
    components: list[Component] = field(default_factory=list)
    root: Path = Path()

    @property
    def xml_path(self) -> Path:
        return self.root / self.jsbsim_model / f"{self.jsbsim_model}.xml"


def load_airframe(name_or_path: str | Path = "flyhil_quad") -> AirframeConfig:
    """Load airframes/<name>.toml (or a .toml path) into its typed config, with clear errors."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = data_dir("airframes") / f"{name_or_path}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"airframe config {path} does not exist")
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    try:
        components = [
            Component(
                name=c["name"],
                mass_kg=float(c["mass_kg"]),
                shape=c["shape"],
                position_m=tuple(c["position_m"]),
                size_m=tuple(c.get("size_m", (0.0, 0.0, 0.0))),
            )
            for c in raw.get("components", [])
        ]
        cfg = AirframeConfig(
            name=path.stem,
            jsbsim_model=raw["jsbsim_model"],
            battery_component=raw["battery_component"],
            components=components,
            root=path.parent,
        )
    except KeyError as e:
        raise ValueError(f"airframe config {path}: missing key {e}") from e
    if cfg.battery_component not in {c.name for c in components}:
        raise ValueError(f"airframe config {path}: battery_component {cfg.battery_component!r} not listed")
    if not cfg.xml_path.is_file():
        raise FileNotFoundError(f"airframe config {path}: JSBSim model {cfg.xml_path} does not exist")
    return cfg
