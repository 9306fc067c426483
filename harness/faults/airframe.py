"""Airframe and battery faults, in the physics: a motor losing thrust, a weak cell, wind, and the at-start
changes (low battery, payload) that become the flight's `Overrides`.

`AirframeFaults.step` runs before every 2 kHz world step and writes the airframe's fault inputs
(airframes/flyhil_quad/flyhil_quad.xml: motor/health-1..4, battery/resistance-scale, battery/capacity-ah and
the disturbance force) only when they change, so a flight whose faults are not active flies the same numbers.

Wind. The air velocity w (cage frame) is the sum of the active wind faults:
- wind_steady: `severity` m/s towards `heading_deg` (0 = +x, 90 = +y);
- wind_gust: the 1-cosine gust of the MIL-F-8785C / JAR discrete-gust model, w = V/2 (1 - cos(2 pi tau / T))
  over its duration T, peak V = `severity`, towards `heading_deg`;
- wind_turbulence: Dryden-like: each axis is white noise through a first-order filter with time constant
  L / V (`length_m`, `airspeed_mps`: the frozen-turbulence hypothesis carries eddies of scale L past at V),
  stationary std sigma = `severity` horizontally and sigma / 2 vertically (near the ground the vertical
  component is the weaker). This is the Dryden longitudinal spectrum's form, used for all three axes.
The force is the airframe's own drag model (its drag/* constants: linear plus quadratic per axis, xy
constants for cage x and y, z for z, body tilt neglected) applied to the air velocity relative to the drone,
less the still-air drag JSBSim already applies: F = D(v) - D(v - w).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from harness.airframe import Overrides
from harness.faults.base import FlightClock, seeded
from harness.faults.spec import FaultSpec
from harness.sim import FT, Sim

KINDS = {"motor_loss", "battery_weak_cell", "wind_steady", "wind_gust", "wind_turbulence"}
AT_START = {"battery_low", "payload"}
RHO_SLUG_FT3_TO_KG_M3 = 515.379


def at_start_overrides(specs: Sequence[FaultSpec], base: Overrides | None, nominal_mass_kg: float) -> Overrides:
    """The flight's Overrides with the at-start faults (low battery, payload) laid over `base`."""
    ov = base or Overrides()
    for s in specs:
        if s.kind == "battery_low":
            ov = replace(ov, soc=s.severity)
        elif s.kind == "payload":
            mass = (nominal_mass_kg if ov.mass_kg is None else ov.mass_kg) + s.severity
            offset = (s.param("offset_x_m"), s.param("offset_y_m"), s.param("offset_z_m"))
            ov = replace(ov, mass_kg=mass, payload_offset_m=offset)
    return ov


class AirframeFaults:
    def __init__(self, sim: Sim, clock: FlightClock, specs: Sequence[FaultSpec], seed: int) -> None:
        self._clock = clock
        self._faults = seeded(specs, seed, KINDS)
        self._wind = [f for f in self._faults if f.spec.kind.startswith("wind_")]
        self._turb = {id(f): [0.0, 0.0, 0.0] for f in self._wind if f.spec.kind == "wind_turbulence"}
        self._dt = sim.config.dt_s
        fdm = sim.fdm
        pm = fdm.get_property_manager()

        def node(path: str):
            return pm.get_node(path, False)

        self._set = {p: node(p).set_double_value for p in (
            *(f"motor/health-{i}" for i in range(1, 5)), "battery/resistance-scale", "battery/capacity-ah",
            "disturbance/force-east-N", "disturbance/force-north-N", "disturbance/force-down-N")}  # fmt: skip
        self._capacity_ah = fdm["battery/capacity-ah"]
        # What the last reset left in each input, so only a change is ever written.
        self._written = {p: 1.0 for p in self._set} | {"battery/capacity-ah": self._capacity_ah} | {
            p: 0.0 for p in self._set if p.startswith("disturbance/")}  # fmt: skip
        self._velocity = [node(f"velocities/v-{a}-fps").get_double_value for a in ("east", "north", "down")]
        rho = fdm["atmosphere/rho-slugs_ft3"] * RHO_SLUG_FT3_TO_KG_M3
        lin_xy, lin_z = fdm["drag/linear-xy-N_s_m"], fdm["drag/linear-z-N_s_m"]
        quad_xy, quad_z = 0.5 * rho * fdm["drag/cda-xy-m2"], 0.5 * rho * fdm["drag/cda-z-m2"]
        self._drag = ((lin_xy, quad_xy), (lin_xy, quad_xy), (lin_z, quad_z))

    def _write(self, path: str, value: float) -> None:
        if self._written[path] != value:
            self._set[path](value)
            self._written[path] = value

    def step(self) -> None:
        t = self._clock()
        health = [1.0, 1.0, 1.0, 1.0]
        resistance, capacity = 1.0, self._capacity_ah
        for f in self._faults:
            if not f.active(t):
                continue
            if f.spec.kind == "motor_loss":
                health[int(f.spec.param("motor")) - 1] *= 1.0 - f.spec.severity
            elif f.spec.kind == "battery_weak_cell":
                resistance *= f.spec.severity
                capacity /= f.spec.severity
        for i, h in enumerate(health):
            self._write(f"motor/health-{i + 1}", h)
        self._write("battery/resistance-scale", resistance)
        self._write("battery/capacity-ah", capacity)
        if self._wind:
            fx, fy, fz = self._wind_force(t)
            self._write("disturbance/force-east-N", fx)
            self._write("disturbance/force-north-N", fy)
            self._write("disturbance/force-down-N", -fz)

    def wind_mps(self, t: float) -> tuple[float, float, float]:
        """The air velocity in the cage frame at flight time t (advancing the turbulence by one step)."""
        w = [0.0, 0.0, 0.0]
        for f in self._wind:
            kind, s = f.spec.kind, f.spec.severity
            if kind == "wind_turbulence":
                state = self._turb[id(f)]
                if not f.active(t):
                    continue
                a = math.exp(-self._dt * f.spec.param("airspeed_mps") / f.spec.param("length_m"))
                noise = f.rng.normal(0.0, 1.0, 3)
                for k, sigma in enumerate((s, s, s / 2)):
                    state[k] = a * state[k] + sigma * math.sqrt(1 - a * a) * float(noise[k])
                    w[k] += state[k]
                continue
            if not f.active(t):
                continue
            speed = s if kind == "wind_steady" else s / 2 * (1 - math.cos(2 * math.pi * (t - f.spec.start_s)
                                                                           / f.spec.duration_s))  # fmt: skip
            h = math.radians(f.spec.param("heading_deg"))
            w[0] += speed * math.cos(h)
            w[1] += speed * math.sin(h)
        return w[0], w[1], w[2]

    def _wind_force(self, t: float) -> tuple[float, float, float]:
        w = self.wind_mps(t)
        if w == (0.0, 0.0, 0.0):
            return 0.0, 0.0, 0.0
        ve, vn, vd = (read() for read in self._velocity)
        v = (ve * FT, vn * FT, -vd * FT)
        return tuple(_drag(v[k], *self._drag[k]) - _drag(v[k] - w[k], *self._drag[k]) for k in range(3))


def _drag(u: float, linear: float, quadratic: float) -> float:
    return u * (linear + quadratic * abs(u))
