"""The cage frame and the NED frame that MAVLink tools (PX4, ArduPilot) use, and the quaternion maths between them.

Cage: x east, y north, z up, with FLU body axes (x forward, y left, z up). NED: x north, y east, z down, with
FRD body axes. Quaternions are (w, x, y, z) and rotate body vectors into the world frame. Each change of
frame is a half-turn: the world one about (1, 1, 0)/sqrt 2, the body one about body x; each is its own inverse,
so the same two constants carry poses both ways.
"""

from __future__ import annotations

import math

Quaternion = tuple[float, float, float, float]
Vector = tuple[float, float, float]

WORLD_HALF_TURN = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)  # ENU <-> NED
BODY_HALF_TURN = (0.0, 1.0, 0.0, 0.0)  # FLU <-> FRD


def quat_mul(a: Quaternion, b: Quaternion) -> Quaternion:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _swap_frames(position: Vector, quaternion: Quaternion) -> tuple[Vector, Quaternion]:
    x, y, z = position
    q = quat_mul(quat_mul(WORLD_HALF_TURN, tuple(quaternion)), BODY_HALF_TURN)
    if q[0] < 0:  # one sign for the same rotation: w >= 0
        q = (-q[0], -q[1], -q[2], -q[3])
    return (y, x, -z), q


def cage_to_ned(position_m: Vector, quaternion: Quaternion) -> tuple[Vector, Quaternion]:
    """Cage position and FLU->cage attitude -> NED position and FRD->NED attitude."""
    return _swap_frames(position_m, quaternion)


def ned_to_cage(position_m: Vector, quaternion: Quaternion) -> tuple[Vector, Quaternion]:
    """NED position and FRD->NED attitude -> cage position and FLU->cage attitude (the inverse of cage_to_ned)."""
    return _swap_frames(position_m, quaternion)
