"""The cage frame: conversions round-trip, and the sim's geodetic state lands where the cage frame says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.cage import (
    CageConfig,
    cage_euler_to_ned,
    cage_to_geodetic,
    euler_to_quat,
    geodetic_to_cage,
    ned_euler_to_cage,
    quat_to_euler,
)
from harness.sim import Sim, Start

R_FT = 6371000 / 0.3048
angles = st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.55, 1.55), st.floats(-math.pi, math.pi))


def rotation(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


@given(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0, 2.4)))
def test_geodetic_round_trip(p):
    back = geodetic_to_cage(*cage_to_geodetic(*p, R_FT), R_FT)
    assert back == pytest.approx(p, abs=1e-12)


@given(angles)
def test_quaternion_euler_round_trip(rpy):
    q = euler_to_quat(*rpy)
    assert sum(c * c for c in q) == pytest.approx(1.0)
    assert rotation(euler_to_quat(*quat_to_euler(q))) == pytest.approx(rotation(q), abs=1e-9)


@given(angles)
def test_ned_euler_round_trip_is_the_same_rotation(rpy):
    back = ned_euler_to_cage(*cage_euler_to_ned(*rpy))
    assert rotation(euler_to_quat(*back)) == pytest.approx(rotation(euler_to_quat(*rpy)), abs=1e-9)


@given(angles)
def test_cage_attitude_is_jsbsims_attitude_in_other_axes(rpy):
    """FLU body in ENU == (NED <- ENU) . (FRD body in NED) . (FLU <- FRD), computed independently."""
    phi, theta, psi = cage_euler_to_ned(*rpy)
    cz, sz, cy, sy, cx, sx = (
        math.cos(psi),
        math.sin(psi),
        math.cos(theta),
        math.sin(theta),
        math.cos(phi),
        math.sin(phi),
    )
    r_ned_frd = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
                 @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))  # fmt: skip
    enu_from_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    frd_from_flu = np.diag([1, -1, -1])
    assert rotation(euler_to_quat(*rpy)) == pytest.approx(enu_from_ned @ r_ned_frd @ frd_from_flu, abs=1e-9)


def test_yaw_zero_faces_east_and_yaw_ninety_faces_north():
    assert rotation(euler_to_quat(0, 0, 0)) @ [1, 0, 0] == pytest.approx([1, 0, 0])
    assert rotation(euler_to_quat(0, 0, math.pi / 2)) @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)


def test_sim_moves_along_the_cage_axes():
    """A drone thrown east and north in JSBSim's NED world moves along +x and +y of the cage frame."""
    sim = Sim()
    sim.reset(Start(position_m=(0.0, 0.0, 2.0), velocity_mps=(1.0, -2.0, 0.0)))
    for _ in range(200):
        sim.step((0.0,) * 4)
    s = sim.state()
    assert s.position_m[0] == pytest.approx(0.1, rel=0.02)
    assert s.position_m[1] == pytest.approx(-0.2, rel=0.02)
    assert s.position_m[2] < 2.0


def test_cage_bounds_and_foil():
    cage = CageConfig()
    assert cage.bounds == ((-1.5, 1.5), (-1.5, 1.5), (0.0, 2.4))
    assert cage.foil_top_m == 1.2
    assert cage.contains((1.5, -1.5, 2.4)) and not cage.contains((1.51, 0, 1))
    with pytest.raises(ValueError, match="foil_top_m"):
        CageConfig(foil_top_m=3.0)
