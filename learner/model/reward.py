"""The paper's reward, computed from motion-capture truth:

    r = -|p - p_goal|^2 - 0.1 (theta_z - theta_goal)^2 - 0.1 |v|^2 - 0.001 |u|^2

p and v in metres and m/s (cage frame), theta_z the yaw in radians with the difference wrapped to
[-pi, pi], u the interval's normalised sub-actions (|u|^2 summed over channels, averaged over the 8
sub-actions). Without yaw actuation the yaw term is dropped.
"""

from __future__ import annotations

import numpy as np

YAW_WEIGHT = 0.1
VELOCITY_WEIGHT = 0.1
CONTROL_WEIGHT = 0.001


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def reward(
    position: np.ndarray,
    goal_position: np.ndarray,
    yaw: np.ndarray,
    goal_yaw: np.ndarray,
    velocity: np.ndarray,
    actions: np.ndarray,
    yaw_enabled: bool,
) -> np.ndarray:
    """Vectorised over leading axes: position, goal_position, velocity (..., 3); yaw, goal_yaw (...);
    actions (..., 8, 4)."""
    r = -np.sum(np.square(np.asarray(position) - goal_position), axis=-1)
    r = r - VELOCITY_WEIGHT * np.sum(np.square(velocity), axis=-1)
    r = r - CONTROL_WEIGHT * np.mean(np.sum(np.square(actions), axis=-1), axis=-1)
    if yaw_enabled:
        r = r - YAW_WEIGHT * np.square(wrap_angle(np.asarray(yaw) - goal_yaw))
    return r.astype(np.float32)
