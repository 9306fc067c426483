"""The sim core: the JSBSim model of the paper's quadrotor in its cage, stepped at the flight controller's rate.

Inputs are four motor commands in [0, 1] (Betaflight order M1..M4) and an optional external force.
Outputs are SI and in the cage frame (harness/cage.py). The motor, battery, drag and wall-contact physics
live in the airframe's JSBSim XML; this file only moves numbers in and out, as few and as cheaply as it
can, because it runs 2000 times per simulated second.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import jsbsim

from harness.airframe import AirframeConfig, Overrides, load_airframe
from harness.cage import FT, CageConfig, cage_euler_to_ned, euler_to_quat, ned_euler_to_cage

LBF = 4.4482216152605  # newtons per pound-force
SLUG_FT2 = 1.3558179483314  # kg m^2 per slug ft^2
LB = 0.45359237  # kg per pound (mass)
INCH = 0.0254
G = 9.80665  # the airframe's planet is built to give exactly this at the cage floor

jsbsim.FGJSBBase().debug_lvl = 0  # JSBSim's start-up banner and load chatter would drown the harness's output


@dataclass(frozen=True)
class SimConfig:
    """[sim] table: the physics step and the world around the airframe."""

    airframe: str = "flyhil_quad"
    dt_s: float = 0.0005  # 2 kHz, Betaflight 3.5's PID loop on this board
    cage: CageConfig = field(default_factory=CageConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and 1e-5 <= self.dt_s <= 0.02):
            raise ValueError(f"sim dt_s={self.dt_s!r} must be between 1e-5 and 0.02 s")


@dataclass(frozen=True)
class Start:
    """A start state in the cage frame. z=None stands the drone on the floor (legs down, at rest)."""

    position_m: tuple[float, float, float | None] = (0.0, 0.0, None)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body_rates_rps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # FLU body axes
    rotor_speed_rad_s: float = 0.0  # all four rotors already spinning at this speed


class SimState(NamedTuple):
    """One instant of the flight. A NamedTuple, not a dataclass: it is built 2000 times per simulated second."""

    t_s: float
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]  # (w, x, y, z), FLU body -> cage frame
    rpy_rad: tuple[float, float, float]
    body_rates_rps: tuple[float, float, float]  # FLU body axes, what a gyro measures
    specific_force_mps2: tuple[float, float, float]  # FLU body axes at the IMU, what an accelerometer feels
    rotor_speed_rad_s: tuple[float, float, float, float]
    battery_voltage_v: float
    battery_current_a: float
    charge_used_ah: float
    soc: float
    wall_force_n: float  # magnitude of the cage's push on the frame (walls, ceiling; not the floor)


class Pose(NamedTuple):
    """The fields of SimState that the mocap and the ToF ring read, at their 1 kHz: see Sim.pose()."""

    t_s: float
    position_m: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]  # (w, x, y, z), FLU body -> cage frame


class AirframeError(ValueError):
    """The airframe's JSBSim file did not load."""


class SimDiverged(RuntimeError):
    """JSBSim's state stopped being finite; carries the offending state."""


class Sim:
    """One JSBSim instance of an airframe in the cage. Not thread-safe; one per process or worker."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        self.airframe: AirframeConfig = load_airframe(self.config.airframe)
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._loaded_inertia: tuple[float, float, float] | None = None
        self._load(self.airframe.xml_path.parent.parent)
        self._nominal = {
            "motor/kT": self._fdm["motor/kT"],
            "motor/lag-c1": self._fdm["motor/lag-c1"],
            "battery/soc-initial": self._fdm["battery/soc-initial"],
        }
        self.nominal_mass_kg = self._fdm["inertia/weight-lbs"] * LB
        self.nominal_inertia_kgm2 = self._inertia()
        self._nominal_cg_in = tuple(self._fdm[f"inertia/cg-{a}-in"] for a in "xyz")
        self.reset(Start())

    # -- loading -------------------------------------------------------------------------------------
    def _load(self, aircraft_root: Path) -> None:
        fdm = jsbsim.FGFDMExec(str(aircraft_root), None)
        fdm.set_debug_level(0)
        fdm.set_aircraft_path(str(aircraft_root))
        # dt must be set before loading: JSBSim computes constant filter coefficients at load time.
        fdm.set_dt(self.config.dt_s)
        xml = aircraft_root / self.airframe.jsbsim_model / f"{self.airframe.jsbsim_model}.xml"
        try:
            loaded = fdm.load_model(self.airframe.jsbsim_model)
        except Exception as e:  # JSBSim raises its own exception types with the parser's message
            raise AirframeError(f"JSBSim could not load airframe {xml}: {str(e).strip()}") from e
        if not loaded:
            raise AirframeError(f"JSBSim could not load airframe {xml} (see JSBSim's message above)")
        fdm["simulation/gravity-model"] = 0  # GM / r^2 on the airframe's J2-free planet
        (x0, x1), (y0, y1), (_, z1) = self.config.cage.bounds
        self._cage_props = {"cage/x-min-m": x0, "cage/x-max-m": x1, "cage/y-min-m": y0, "cage/y-max-m": y1,
                            "cage/z-max-m": z1}  # fmt: skip
        self._fdm = fdm
        fdm.run_ic()  # the mass balance (and so the CG) is known only after a first pass
        self._radius_ft = fdm["inertial/sea-level-radius_ft"]
        self._leg_depth_m = self._contact_depth(aircraft_root)
        pm = fdm.get_property_manager()

        def node(path: str) -> jsbsim.FGPropertyNode:
            n = pm.get_node(path, False)
            if n is None:  # a typo would otherwise be a silent no-op (JSBSim creates unknown properties)
                raise KeyError(f"airframe {self.airframe.jsbsim_model} has no property {path}")
            return n

        self._cmd = [node(f"fcs/motor-cmd-{i}").set_double_value for i in range(1, 5)]
        self._dist = [node(f"disturbance/force-{a}-N").set_double_value for a in ("north", "east", "down")]
        names = [
            "position/lat-gc-rad", "position/long-gc-rad", "position/h-sl-ft",
            "velocities/v-east-fps", "velocities/v-north-fps", "velocities/v-down-fps",
            "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
            "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
            "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2", "accelerations/a-pilot-z-ft_sec2",
            *(f"motor/speed-rad_s-{i}" for i in range(1, 5)),
            "battery/voltage-V", "battery/current-A", "battery/charge-used-ah", "battery/soc",
            *(f"cage/force-{w}-lbf" for w in ("east", "west", "north", "south", "ceiling")),
        ]  # fmt: skip
        self._reads = [node(n).get_double_value for n in names]

    def _contact_depth(self, aircraft_root: Path) -> float:
        """How far the lowest contact point sits below the CG, metres: the resting height on the floor."""
        xml = aircraft_root / self.airframe.jsbsim_model / f"{self.airframe.jsbsim_model}.xml"
        zs = [float(c.find("location/z").text) for c in ET.parse(xml).getroot().iter("contact")]
        return self._fdm["inertia/cg-z-in"] * INCH - min(zs)

    def _inertia(self) -> tuple[float, float, float]:
        return tuple(self._fdm[f"inertia/i{a}{a}-slugs_ft2"] * SLUG_FT2 for a in "xyz")

    def _reload_with_inertia(self, inertia: tuple[float, float, float] | None) -> None:
        """Inertia is read-only in JSBSim at run time: patch the XML's empty-mass inertia and reload."""
        if inertia == self._loaded_inertia:
            return
        if inertia is None:
            self._load(self.airframe.xml_path.parent.parent)
        else:
            if self._tmp is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="flyhil-airframe-")
            tree = ET.parse(self.airframe.xml_path)
            mb = tree.getroot().find("mass_balance")
            for axis, want, nominal in zip("xyz", inertia, self.nominal_inertia_kgm2, strict=True):
                el = mb.find(f"i{axis}{axis}")
                el.text = repr(float(el.text) + want - nominal)  # the battery's parallel-axis term stays
            model_dir = Path(self._tmp.name) / self.airframe.jsbsim_model
            model_dir.mkdir(exist_ok=True)
            tree.write(model_dir / f"{self.airframe.jsbsim_model}.xml")
            self._load(Path(self._tmp.name))
        self._loaded_inertia = inertia

    # -- episode -------------------------------------------------------------------------------------
    @property
    def rest_height_m(self) -> float:
        """CG height of the drone standing on its legs on the floor."""
        return self._leg_depth_m

    def hover_rotor_speed(self, overrides: Overrides | None = None) -> float:
        """Rotor speed at which four rotors carry the airframe (with these overrides) exactly."""
        ov = overrides or Overrides()
        mass = self.nominal_mass_kg if ov.mass_kg is None else ov.mass_kg
        kT = self._nominal["motor/kT"] * (ov.thrust_scale or 1.0)
        return math.sqrt(mass * G / (4 * kT))

    def reset(self, start: Start | None = None, overrides: Overrides | None = None) -> SimState:
        """Put the drone at `start` with fresh battery accounting, without reloading (unless inertia changes).

        Overrides last for this episode only: a reset without them restores the airframe file's values.
        """
        start = start or Start()
        ov = overrides or Overrides()
        self._reload_with_inertia(ov.inertia_kgm2)
        fdm = self._fdm
        # A reset restores every property the XML declares (overrides, cage, rotor speeds) to its declared
        # value, so those are written after it; run_ic then seeds the integrators with the true inputs.
        fdm.reset_to_initial_conditions(0)
        x, y, z = start.position_m
        z = self._leg_depth_m if z is None else z
        if not self.config.cage.contains((x, y, z)):
            raise ValueError(f"start position {(x, y, z)!r} is outside the cage {self.config.cage.bounds}")
        phi, theta, psi = cage_euler_to_ned(*start.rpy_rad)
        vx, vy, vz = start.velocity_mps
        p, q, r = start.body_rates_rps
        ic = {
            "ic/lat-gc-rad": y / (self._radius_ft * FT), "ic/long-gc-rad": x / (self._radius_ft * FT),
            "ic/h-sl-ft": z / FT, "ic/terrain-elevation-ft": 0.0,
            "ic/phi-rad": phi, "ic/theta-rad": theta, "ic/psi-true-rad": psi,
            "ic/vn-fps": vy / FT, "ic/ve-fps": vx / FT, "ic/vd-fps": -vz / FT,
            "ic/p-rad_sec": p, "ic/q-rad_sec": -q, "ic/r-rad_sec": -r,
        }  # fmt: skip
        # JSBSim derives each initial-condition setting from the ones before it (an Euler angle re-derives
        # the other two from the previous orientation, a latitude uses the previous radius), so the last
        # bits of a start would depend on the episode before. Zeroing every setting first (three passes:
        # one leaves ~1e-17 residues) makes each reset start from the same place.
        for _ in range(3):
            for k in ic:
                fdm[k] = 0.0
        for k, v in (ic | self._cage_props).items():
            fdm[k] = v
        fdm["motor/kT"] = self._nominal["motor/kT"] * (ov.thrust_scale or 1.0)
        fdm["motor/lag-c1"] = 1.0 / ov.motor_tau_s if ov.motor_tau_s else self._nominal["motor/lag-c1"]
        fdm["battery/soc-initial"] = self._nominal["battery/soc-initial"] if ov.soc is None else ov.soc
        payload = (ov.mass_kg - self.nominal_mass_kg) if ov.mass_kg is not None else 0.0
        fdm["inertia/pointmass-weight-lbs[1]"] = payload / LB
        # Body FLU offset from the nominal CG -> structural frame (X aft, Y right, Z up), inches.
        cx, cy, cz = self._nominal_cg_in
        ox, oy, oz = ov.payload_offset_m
        fdm["inertia/pointmass-location-X-inches[1]"] = cx - ox / INCH
        fdm["inertia/pointmass-location-Y-inches[1]"] = cy - oy / INCH
        fdm["inertia/pointmass-location-Z-inches[1]"] = cz + oz / INCH

        for i in range(1, 5):
            fdm[f"motor/speed-rad_s-{i}"] = start.rotor_speed_rad_s
        for set_cmd in self._cmd:
            set_cmd(0.0)
        for set_force in self._dist:
            set_force(0.0)
        # run_ic seeds the integrators with forces from the models' previous pass, which still belong to
        # the last episode (a wall contact, say); a second pass sees only this episode's forces.
        fdm.run_ic()
        fdm.run_ic()
        return self.state()

    def step(self, motor_cmd: Sequence[float], disturbance_n: Sequence[float] | None = None) -> None:
        """Advance one dt with four motor commands in [0, 1] and an optional force (N, cage frame)."""
        c1, c2, c3, c4 = motor_cmd
        # Comparisons against the range also reject NaN, which compares false with everything.
        if not (0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0 and 0.0 <= c4 <= 1.0):
            bad = [(i + 1, c) for i, c in enumerate(motor_cmd) if not 0.0 <= c <= 1.0]
            raise ValueError(f"motor command(s) outside [0, 1] or NaN: {', '.join(f'M{i}={c!r}' for i, c in bad)}")
        cmd = self._cmd
        cmd[0](c1)
        cmd[1](c2)
        cmd[2](c3)
        cmd[3](c4)
        if disturbance_n is not None:
            fx, fy, fz = disturbance_n
            if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
                raise ValueError(f"disturbance force {tuple(disturbance_n)!r} is not finite")
            self._dist[0](fy)  # north
            self._dist[1](fx)  # east
            self._dist[2](-fz)  # down
        self._fdm.run()

    @property
    def fdm(self) -> jsbsim.FGFDMExec:
        """The JSBSim instance, for reading any property (tests, tools); write only declared inputs."""
        return self._fdm

    @property
    def time_s(self) -> float:
        return self._fdm.get_sim_time()

    def state(self) -> SimState:
        """The current state; raises SimDiverged if JSBSim's numbers are no longer finite."""
        (lat, lon, h, ve, vn, vd, phi, theta, psi, p, q, r, ax, ay, az,
         w1, w2, w3, w4, volt, amp, ah, soc, fe, fw, fn, fs, fc) = [read() for read in self._reads]  # fmt: skip
        rf = self._radius_ft * FT
        rpy = ned_euler_to_cage(phi, theta, psi)
        s = SimState(
            t_s=self._fdm.get_sim_time(),
            position_m=(lon * rf, lat * rf, h * FT),
            velocity_mps=(ve * FT, vn * FT, -vd * FT),
            quaternion=euler_to_quat(*rpy),
            rpy_rad=rpy,
            body_rates_rps=(p, -q, -r),
            specific_force_mps2=(ax * FT, -ay * FT, -az * FT),
            rotor_speed_rad_s=(w1, w2, w3, w4),
            battery_voltage_v=volt,
            battery_current_a=amp,
            charge_used_ah=ah,
            soc=soc,
            wall_force_n=math.hypot(fe - fw, fn - fs, fc) * LBF,
        )
        if not math.isfinite(lat + lon + h + ve + vn + vd + phi + theta + psi + p + q + r + ax + ay + az + volt):
            raise SimDiverged(f"JSBSim state is not finite at t={s.t_s:.4f} s: {s}")
        return s

    def pose(self) -> Pose:
        """state()'s t_s, position_m and quaternion, the same numbers at half its cost: the sensors' read.

        It checks the same properties as state() for divergence and raises the same SimDiverged.
        """
        reads = self._reads
        lat, lon, h, ve, vn, vd, phi, theta, psi, p, q, r, ax, ay, az = [read() for read in reads[:15]]
        volt = reads[19]()
        if not math.isfinite(lat + lon + h + ve + vn + vd + phi + theta + psi + p + q + r + ax + ay + az + volt):
            self.state()  # raises SimDiverged with the whole state in its message
        rf = self._radius_ft * FT
        return Pose(
            self._fdm.get_sim_time(), (lon * rf, lat * rf, h * FT), euler_to_quat(*ned_euler_to_cage(phi, theta, psi))
        )


def trim_hover_command(sim: Sim, overrides: Overrides | None = None, settle_s: float = 0.4) -> float:
    """The motor command that holds the drone still in the air, found by bisection on the sim itself.

    Each try starts mid-cage with rotors at hover speed and measures the vertical velocity gained over
    `settle_s`. Leaves the sim reset at the last try; reset it before flying.
    """
    lo, hi = 0.0, 1.0
    steps = round(settle_s / sim.config.dt_s)
    for _ in range(20):
        mid = (lo + hi) / 2
        sim.reset(Start(position_m=(0.0, 0.0, 1.2), rotor_speed_rad_s=sim.hover_rotor_speed(overrides)), overrides)
        for _ in range(steps):
            sim.step((mid, mid, mid, mid))
        if sim.state().velocity_mps[2] > 0:
            hi = mid
        else:
            lo = mid
    return (lo + hi) / 2
