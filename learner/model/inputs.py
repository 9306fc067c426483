"""What the networks see: the action and goal layouts, the data config a checkpoint stores, and the
observation columns a configuration's model reads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learner.model.vld import OBS_CLIP
from learner.onboard.preprocess import yaw_of
from learner.timing import SUB_ACTIONS

CHANNELS = ("roll", "pitch", "yaw", "throttle")  # an action's channels, as the FC's sticks
ACT_DIM = SUB_ACTIONS * len(CHANNELS)  # an interval's 8 sub-actions, flattened
GOAL_DIM = 5  # goal features: position / goal_scale (3), cos and sin of the goal yaw


@dataclass
class DataConfig:
    streams: tuple[str, ...] = ("mocap_pose", "mocap_velocity", "imu_attitude", "imu_acc", "battery")  # model sees
    window: int = 40  # steps per training window (the paper: 40 to 80)
    val_fraction: float = 0.2  # whole episodes held out for validation
    relabel_prob: float = 0.5  # chance a window's goal is replaced by a random one
    near_goal_m: float = 0.5  # the reward head's own fit draws half its goals within this distance of the drone
    goal_low: tuple[float, float, float] = (-1.0, -1.0, 0.5)  # box random goals are drawn from, cage frame, m
    goal_high: tuple[float, float, float] = (1.0, 1.0, 1.5)
    goal_scale: float = 2.0  # m; goal positions are divided by it before they enter a network
    reward_scale: float = 1.0  # rewards are multiplied by it to keep them O(1)
    # 0 or 1: which recorded action drives z_t -> z_{t+1} (learner/training/windows.py). 1, the paper's timing
    # figure: an action flown in (t, t+1] shows in the velocity mostly at t+2 (the 54 ms command smoothing, the
    # angle loop, the mocap's backward difference); estimate_action_delay checks it against recorded flights.
    action_delay: int = 1
    # The IMU attitude's yaw columns (MSP_ATTITUDE's heading, normalised over -180..180 deg), which jump from one
    # end to the other whenever the drone turns through 180 deg. The mocap sees the yaw without the jump in the
    # pose's 6D rotation, so a preset may leave these columns out (docs/experiments/imu-yaw.md).
    imu_yaw: bool = True


def goal_yaw(goal: np.ndarray) -> np.ndarray:
    """Yaw (rad) of goal poses (..., 7) = (x, y, z, qw, qx, qy, qz): the same yaw the recorder's reward uses."""
    return yaw_of(goal[..., 3:7])


def goal_features(goal: np.ndarray, goal_scale: float) -> np.ndarray:
    """What the reward, value and policy networks see of a goal pose (..., 7): (..., GOAL_DIM). Clipped like
    observations, so a wild goal cannot overflow a network."""
    yaw = goal_yaw(goal)
    pos = np.clip(goal[..., :3] / goal_scale, -OBS_CLIP, OBS_CLIP)
    return np.concatenate([pos, np.cos(yaw)[..., None], np.sin(yaw)[..., None]], -1).astype(np.float32)


def obs_columns(obs_slices: dict[str, tuple[int, int]], streams: tuple[str, ...], imu_yaw: bool = True) -> np.ndarray:
    """Indices into a full obs row of the chosen streams (the controller picks them out of obs_step); without
    `imu_yaw` (DataConfig), less the yaw of each IMU attitude sample (roll, pitch, yaw)."""
    columns = []
    for name in streams:
        index = np.arange(*obs_slices[name])
        if name == "imu_attitude" and not imu_yaw:
            index = index[(index - index[0]) % 3 != 2]
        columns.append(index)
    return np.concatenate(columns)
