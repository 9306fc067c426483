"""The sim core against physics facts: hover, free fall, torques over inertia, battery sag, contacts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from harness.airframe import Overrides
from harness.cage import CageConfig
from harness.sim import LBF, SLUG_FT2, Sim, SimConfig, Start, trim_hover_command

G = 9.80665
ARM = 0.062  # motor offset in x and y, metres (airframe XML)
# Betaflight 3.5 QUAD X mixer {roll, pitch, yaw} per motor M1..M4 (betaflight-msp.md).
MIX = {"roll": (-1, -1, 1, 1), "pitch": (1, -1, 1, -1), "yaw": (-1, 1, 1, -1)}
# Motor positions in the body frame FLU (x forward, y left): M1 rear right, M2 front right, M3 rear left, M4 front left.
MOTOR_XY = ((-ARM, -ARM), (ARM, -ARM), (-ARM, ARM), (ARM, ARM))


@pytest.fixture(scope="module")
def sim() -> Sim:
    return Sim()


@pytest.fixture(scope="module")
def hover_cmd(sim: Sim) -> float:
    return trim_hover_command(sim)


def hover_start(sim: Sim, z: float = 1.2, **kw) -> Start:
    return Start(position_m=(0.0, 0.0, z), rotor_speed_rad_s=sim.hover_rotor_speed(), **kw)


def fly(sim: Sim, cmd, seconds: float) -> None:
    u = tuple(cmd) if not isinstance(cmd, float) else (cmd,) * 4
    for _ in range(round(seconds / sim.config.dt_s)):
        sim.step(u)


def test_specific_force_at_rest_is_g_up(sim):
    sim.reset(Start())
    fly(sim, 0.0, 0.5)
    s = sim.state()
    assert s.position_m[2] == pytest.approx(sim.rest_height_m, abs=2e-3)
    assert s.specific_force_mps2 == pytest.approx((0.0, 0.0, G), abs=1e-3)
    assert max(map(abs, s.velocity_mps)) < 1e-4


def test_hover_equilibrium_thrust_equals_weight(sim, hover_cmd):
    sim.reset(hover_start(sim))
    fly(sim, hover_cmd, 1.0)
    s = sim.state()
    thrust = sum(sim.fdm["motor/kT"] * w * w for w in s.rotor_speed_rad_s)
    mass = sim.fdm["inertia/mass-slugs"] * 14.593903
    assert thrust == pytest.approx(mass * G, rel=2e-3)
    assert abs(s.velocity_mps[2]) < 0.02  # only the slow battery drain moves it
    assert abs(s.position_m[2] - 1.2) < 0.01
    assert s.specific_force_mps2[2] == pytest.approx(G, rel=3e-3)
    # Hover needs 32 to 40 % of the maximum thrust on 4-inch props of this class.
    assert 0.3 < hover_cmd < 0.5


def test_free_fall_without_drag_follows_g(sim):
    sim.reset(Start(position_m=(0.0, 0.0, 2.0)))
    for name in ("linear-xy-N_s_m", "linear-z-N_s_m", "cda-xy-m2", "cda-z-m2"):
        sim.fdm[f"drag/{name}"] = 0.0  # until the next reset
    t = 0.5
    fly(sim, 0.0, t)
    s = sim.state()
    assert s.position_m[2] == pytest.approx(2.0 - G * t * t / 2, abs=2e-4)
    assert s.velocity_mps[2] == pytest.approx(-G * t, abs=1e-3)
    assert s.specific_force_mps2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)  # an accelerometer in free fall


def test_free_fall_with_drag_falls_slower(sim):
    sim.reset(Start(position_m=(0.0, 0.0, 2.3)))
    fly(sim, 0.0, 0.6)
    s = sim.state()
    v = -s.velocity_mps[2]
    assert 0.9 * G * 0.6 < v < G * 0.6
    assert s.specific_force_mps2[2] > 0  # drag pushes up on a falling body


def angular_acceleration(sim: Sim, cmd, window_steps: int = 20):
    """(measured, expected) body angular acceleration, FLU, over a short window of differential thrust."""
    dt = sim.config.dt_s
    kT, kQ = sim.fdm["motor/kT"], sim.fdm["motor/kQ"]
    inertia = np.array([sim.fdm[f"inertia/i{a}{a}-slugs_ft2"] * SLUG_FT2 for a in "xyz"])
    fly(sim, cmd, 0.03)  # let the motor lag build a difference
    s0 = sim.state()
    torques = []
    for _ in range(window_steps):
        w2 = np.square(sim.state().rotor_speed_rad_s)
        thrust = kT * w2
        tau_x = sum(y * t for (_, y), t in zip(MOTOR_XY, thrust, strict=True))
        tau_y = -sum(x * t for (x, _), t in zip(MOTOR_XY, thrust, strict=True))
        tau_z = kQ * (w2[0] + w2[3] - w2[1] - w2[2])  # CW props M1, M4 turn the body counter-clockwise
        torques.append((tau_x, tau_y, tau_z))
        sim.step(cmd)
    s1 = sim.state()
    measured = (np.array(s1.body_rates_rps) - np.array(s0.body_rates_rps)) / (window_steps * dt)
    return measured, np.mean(torques, axis=0) / inertia


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw"])
def test_differential_thrust_matches_torque_over_inertia(sim, hover_cmd, axis):
    delta = 0.05
    cmd = tuple(hover_cmd + delta * m for m in MIX[axis])
    sim.reset(hover_start(sim))
    measured, expected = angular_acceleration(sim, cmd)
    i = ["roll", "pitch", "yaw"].index(axis)
    assert measured[i] == pytest.approx(expected[i], rel=0.05)
    # Betaflight's signs: +roll is right wing down (+x in FLU), +pitch is nose down (+y in FLU);
    # a positive yaw mix speeds up the counter-clockwise props M2, M3, which turns the nose right (-z in FLU).
    assert measured[i] * (-1 if axis == "yaw" else 1) > 0
    others = [j for j in range(3) if j != i]
    assert np.all(np.abs(measured[others]) < 0.02 * abs(measured[i]))


def test_clockwise_props_yaw_the_body_counter_clockwise(sim, hover_cmd):
    # Props in: M1 and M4 spin clockwise seen from above; their drag torque on the air turns the body the other way.
    up = hover_cmd + 0.08
    sim.reset(hover_start(sim))
    fly(sim, (up, hover_cmd, hover_cmd, up), 0.3)
    s = sim.state()
    assert s.body_rates_rps[2] > 0.1  # counter-clockwise seen from above: yaw rate positive about +z (up)
    assert s.rpy_rad[2] > 0


def test_hover_command_rises_as_battery_drains(sim):
    cmds = [trim_hover_command(sim, Overrides(soc=soc)) for soc in (1.0, 0.6, 0.3, 0.1)]
    assert all(a < b for a, b in itertools.pairwise(cmds)), cmds


def max_thrust_per_motor(sim: Sim, soc: float) -> float:
    sim.reset(hover_start(sim, z=0.3), Overrides(soc=soc))
    fly(sim, 1.0, 0.25)
    return sim.fdm["motor/kT"] * np.mean(np.square(sim.state().rotor_speed_rad_s))


def test_max_thrust_on_full_battery_and_falls_with_charge(sim):
    full, low = max_thrust_per_motor(sim, 1.0), max_thrust_per_motor(sim, 0.2)
    assert 5.0 <= full <= 6.5  # 1808-2600kv, 4-inch tri-blade, 4S: public figures
    assert low < 0.9 * full


def test_long_hover_on_draining_battery_needs_rising_command():
    """Four minutes of altitude hold: the command creeps up while terminal voltage falls."""
    sim = Sim(SimConfig(dt_s=0.002))
    cmd = trim_hover_command(sim)
    sim.reset(hover_start(sim, z=1.0))
    integral, log = 0.0, []
    for k in range(round(240 / 0.002)):
        if k % 10 == 0:  # a 50 Hz altitude hold, as any outer loop would be
            s = sim.state()
            err = 1.0 - s.position_m[2]
            integral += err * 0.02
            cmd_k = min(1.0, max(0.0, cmd + 0.3 * err - 0.2 * s.velocity_mps[2] + 0.2 * integral))
            log.append((s.t_s, cmd_k, s.battery_voltage_v, s.position_m[2]))
        sim.step((cmd_k,) * 4)
    t, c, v, z = np.array(log).T
    first, last = t < 20, t > 220
    assert c[last].mean() > c[first].mean() + 0.01
    assert v[last].mean() < v[first].mean() - 0.3
    assert np.all(np.abs(z[t > 5] - 1.0) < 0.05)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    azimuth=st.floats(0, 2 * math.pi),
    elevation=st.floats(-math.pi / 2, math.pi / 2),
    speed=st.floats(0.5, 6.0),
    rpy=st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi)),
    throttle=st.sampled_from([0.0, 0.4, 1.0]),
)
# Found by hypothesis: a near-inverted drone at full throttle once drove a single soft contact 9 cm into the floor.
@example(azimuth=0.0, elevation=1.0, speed=3.0, rpy=(2.5, 0.0, 0.0), throttle=1.0)
def test_contact_at_speed_keeps_the_drone_in_the_cage(sim, azimuth, elevation, speed, rpy, throttle):
    cage = CageConfig()
    v = (
        speed * math.cos(elevation) * math.cos(azimuth),
        speed * math.cos(elevation) * math.sin(azimuth),
        speed * math.sin(elevation),
    )
    # Start 0.3 m from the walls, floor or ceiling the velocity points at, so the hit comes at full speed.
    start = (1.2 * np.sign(v[0]), 1.2 * np.sign(v[1]), 1.2 + 0.9 * np.sign(v[2]))
    sim.reset(Start(position_m=start, rpy_rad=rpy, velocity_mps=v, rotor_speed_rad_s=1000.0))
    for _ in range(1500):
        sim.step((throttle,) * 4)
        s = sim.state()
        assert cage.contains(s.position_m, margin=0.01), s
        assert all(map(math.isfinite, (*s.position_m, *s.velocity_mps, *s.body_rates_rps)))
    assert max(map(abs, s.velocity_mps)) < 15.0


@pytest.mark.parametrize("wall_axis, direction", [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)])
def test_wall_bump_bounces_back_and_keeps_flying(sim, hover_cmd, wall_axis, direction):
    v = [0.0, 0.0, 0.0]
    v[wall_axis] = 4.0 * direction
    start = [0.0, 0.0, 1.2]
    start[wall_axis] = 1.1 * direction if wall_axis < 2 else 1.9
    sim.reset(Start(position_m=tuple(start), velocity_mps=tuple(v), rotor_speed_rad_s=sim.hover_rotor_speed()))
    peak_force = 0.0
    for _ in range(round(0.5 / sim.config.dt_s)):
        sim.step((hover_cmd,) * 4)
        peak_force = max(peak_force, sim.state().wall_force_n)
    s = sim.state()
    assert peak_force > 10.0  # it hit something
    assert s.velocity_mps[wall_axis] * direction < 0  # and bounced back
    assert abs(s.rpy_rad[0]) < 0.2 and abs(s.rpy_rad[1]) < 0.2  # still upright, still flying
    assert s.position_m[2] > 0.5


def reference_flight(sim: Sim, hover_cmd: float) -> list:
    sim.reset(hover_start(sim, rpy_rad=(0.1, -0.05, 0.7), body_rates_rps=(0.2, 0.0, -0.3)))
    out = []
    for k in range(1000):
        c = hover_cmd + 0.02 * math.sin(k / 50)
        sim.step((c, hover_cmd, hover_cmd, c))
        out.append(sim.state())
    return out


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    start=st.tuples(st.floats(-1.3, 1.3), st.floats(-1.3, 1.3), st.floats(0.2, 2.2)),
    velocity=st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(-6, 6)),
    yaw=st.floats(-math.pi, math.pi),
    throttle=st.floats(0, 1),
    mass=st.floats(0.7, 1.2),
)
def test_reset_twice_gives_identical_trajectories(sim, hover_cmd, start, velocity, yaw, throttle, mass):
    first = reference_flight(sim, hover_cmd)
    # Any other episode in between, walls and floor included, must leave no trace in the next one.
    sim.reset(Start(position_m=start, rpy_rad=(0.3, 0.2, yaw), velocity_mps=velocity), Overrides(mass_kg=mass, soc=0.5))
    fly(sim, throttle, 0.5)
    second = reference_flight(sim, hover_cmd)
    diffs = [(i, f) for i, (a, b) in enumerate(zip(first, second, strict=True)) for f in a._fields
             if getattr(a, f) != getattr(b, f)]  # fmt: skip
    assert not diffs, (diffs[:3], first[diffs[0][0]], second[diffs[0][0]])  # every float bit-identical


def test_start_pose_and_velocity_are_what_reset_was_given(sim):
    start = Start(position_m=(0.4, -0.7, 1.3), rpy_rad=(0.2, -0.1, 2.5), velocity_mps=(0.5, -0.3, 0.2),
                  body_rates_rps=(0.1, -0.2, 0.3))  # fmt: skip
    s = sim.reset(start)
    assert s.position_m == pytest.approx(start.position_m, abs=1e-8)  # JSBSim holds ~R + h: 1e-9 m steps
    assert s.rpy_rad == pytest.approx(start.rpy_rad, abs=1e-9)
    assert s.velocity_mps == pytest.approx(start.velocity_mps, abs=1e-9)
    assert s.body_rates_rps == pytest.approx(start.body_rates_rps, abs=1e-9)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -2.0])
def test_tilted_thrust_accelerates_along_the_quaternion_up_axis(sim, hover_cmd, yaw):
    """The attitude the sim reports is the one JSBSim flies: thrust pushes along the body's +z in the cage."""
    sim.reset(hover_start(sim, rpy_rad=(0.15, 0.1, yaw)))
    fly(sim, hover_cmd, 0.05)
    v0 = np.array(sim.state().velocity_mps)
    fly(sim, hover_cmd, 0.05)
    s = sim.state()
    accel = (np.array(s.velocity_mps) - v0) / 0.05 + np.array([0.0, 0.0, G])
    w, x, y, z = s.quaternion
    body_up = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert np.dot(accel / np.linalg.norm(accel), body_up) > 0.995


@pytest.mark.parametrize("bad", [1.01, -0.01, float("nan"), float("inf")])
def test_motor_command_outside_range_is_rejected_by_name(sim, bad):
    sim.reset(Start())
    with pytest.raises(ValueError, match=r"M3=(1\.01|-0\.01|nan|inf)"):
        sim.step((0.5, 0.5, bad, 0.5))


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_disturbance_is_rejected(sim, bad):
    sim.reset(Start())
    with pytest.raises(ValueError, match="disturbance"):
        sim.step((0.5,) * 4, disturbance_n=(0.0, bad, 0.0))


def test_disturbance_force_accelerates_the_drone(sim):
    sim.reset(Start(position_m=(0.0, 0.0, 1.5)))
    for name in ("linear-xy-N_s_m", "linear-z-N_s_m", "cda-xy-m2", "cda-z-m2"):
        sim.fdm[f"drag/{name}"] = 0.0
    for _ in range(400):
        sim.step((0.0,) * 4, disturbance_n=(1.0, -0.5, 0.0))
    s = sim.state()
    mass = sim.fdm["inertia/weight-lbs"] * LBF / G
    assert s.velocity_mps[0] == pytest.approx(1.0 / mass * 0.2, rel=0.01)
    assert s.velocity_mps[1] == pytest.approx(-0.5 / mass * 0.2, rel=0.01)
