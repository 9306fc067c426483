"""Domain randomisation: per-episode airframe parameters drawn from ranges, for training and evaluation.

`RandomisationConfig` ([randomisation] table, loaded with learner.config.from_toml) gives each parameter a
closed range [lo, hi] (None: not randomised); `draw` turns a seed into the episode's `Overrides`, uniformly
within each range, so the same seed always gives the same airframe. Inertia is scaled by one factor on all
three principal axes, which keeps the moments a rigid body's (the triangle inequality holds under scaling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from harness.airframe import Overrides, load_airframe, mass_properties
from learner.config import from_toml

SEED_SALT = 0xD0AA1  # the draw's stream, apart from the devices' and the faults' own


@dataclass(frozen=True)
class RandomisationConfig:
    mass_kg: tuple[float, float] | None = None  # total take-off mass
    inertia_scale: tuple[float, float] | None = None  # factor on the nominal principal inertia
    thrust_scale: tuple[float, float] | None = None  # factor on the rotor thrust constant kT
    motor_tau_s: tuple[float, float] | None = None  # motor time constant
    soc: tuple[float, float] | None = None  # battery state of charge at the start

    def __post_init__(self) -> None:
        limits = Overrides.RANGES | {"inertia_scale": (0.2, 5.0)}
        for f in fields(self):
            r = getattr(self, f.name)
            if r is None:
                continue
            lo_ok, hi_ok = limits[f.name]
            if not (len(r) == 2 and all(math.isfinite(v) for v in r) and lo_ok <= r[0] <= r[1] <= hi_ok):
                raise ValueError(f"randomisation {f.name}={r!r}: need [lo, hi] with {lo_ok} <= lo <= hi <= {hi_ok}")


def draw(config: RandomisationConfig, seed: int, nominal_inertia_kgm2: tuple[float, float, float]) -> Overrides:
    """The episode's overrides for `seed`: each randomised parameter uniform in its range."""
    rng = np.random.default_rng([seed, SEED_SALT])
    # One draw per field whether or not it is randomised, so adding a range never shifts the others.
    u = rng.random(len(fields(config)))
    values = {}
    for f, x in zip(fields(config), u, strict=True):
        r = getattr(config, f.name)
        if r is not None:
            values[f.name] = r[0] + float(x) * (r[1] - r[0])
    scale = values.pop("inertia_scale", None)
    inertia = tuple(scale * i for i in nominal_inertia_kgm2) if scale is not None else None
    return Overrides(inertia_kgm2=inertia, **values)


def nominal_inertia() -> tuple[float, float, float]:
    """The airframe's principal inertia from its component breakdown (what its JSBSim file holds)."""
    return tuple(float(i) for i in np.diag(mass_properties(load_airframe().components).inertia_kgm2))


def load_randomisation(path: str | Path) -> RandomisationConfig:
    return from_toml(RandomisationConfig, path, "randomisation")
