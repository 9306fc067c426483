"""Synthetic flights in the recorded-flight format, for tests, benchmarks and smoke runs of `flyhil train`.

A point mass in the cage: roll and pitch commands accelerate it along y and x, throttle along z, with drag;
the exploration policy is a slowly varying random command, like the paper's exploration. Observations are
the mocapvel streams (pose, velocity, IMU attitude and acceleration, battery) normalised to [-1, 1], under the
recorder's stream names (learner.onboard.streams) but without its 6D rotation and 9 ms sub-samples.
"""

from __future__ import annotations

import numpy as np

from learner.model.reward import reward
from learner.onboard.episode import Episode
from learner.timing import STEP_S, SUB_ACTIONS

POSITION_SCALE = 2.0  # m -> normalised
VELOCITY_SCALE = 2.0  # m/s -> normalised
GAIN = 1.5  # m/s^2 per unit of command
DRAG = 0.6  # 1/s


def flight(name: str, steps: int = 400, seed: int = 0, obs_noise: float = 0.005) -> Episode:
    rng = np.random.default_rng(seed)
    cmd = np.zeros(3)
    actions = np.zeros((steps, SUB_ACTIONS, 4), np.float32)
    pos = np.zeros((steps, 3))
    vel = np.zeros((steps, 3))
    acc_log = np.zeros((steps, 3))
    p, v = rng.uniform([-1, -1, 0.3], [1, 1, 1.5]), np.zeros(3)
    dt = STEP_S / SUB_ACTIONS
    acc = np.zeros(3)
    for t in range(steps):
        pos[t], vel[t], acc_log[t] = p, v, acc
        # actions[t] is flown in (t, t+1]: it moves the state recorded at t+1, never the one at t.
        cmd = 0.9 * cmd + 0.1 * rng.normal(0, 1.0, 3) - 0.05 * (p - [0, 0, 1])
        cmd = np.clip(cmd, -1, 1)
        for k in range(SUB_ACTIONS):
            actions[t, k] = (cmd[1], cmd[0], 0.0, cmd[2])  # roll moves y, pitch moves x
            acc = GAIN * np.array([cmd[0], cmd[1], cmd[2]]) - DRAG * v
            v = v + dt * acc
            p = p + dt * v
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (steps, 1))
    battery = np.linspace(0.8, 0.6, steps)[:, None]
    # Attitude follows the commanded roll and pitch one interval late; acceleration is the last sub-step's.
    attitude = np.concatenate([np.zeros((1, 4)), actions[:-1, -1]])[:, [0, 1, 2]] * [0.5, 0.5, 0.0]
    obs = np.concatenate([pos / POSITION_SCALE, quat, vel / VELOCITY_SCALE, attitude, acc_log / 4.0, battery], 1)
    obs = np.clip(obs + rng.normal(0, obs_noise, obs.shape), -1, 1).astype(np.float32)
    goal = np.tile(np.array([0.5, -0.5, 1.0, 1, 0, 0, 0], np.float32), (steps, 1))
    yaw = np.zeros(steps, np.float32)
    return Episode(
        name=name, config="mocapvel", seed=seed, t_s=np.arange(steps) * STEP_S, obs=obs,
        obs_slices={"mocap_pose": (0, 7), "mocap_velocity": (7, 10), "imu_attitude": (10, 13), "imu_acc": (13, 16),
                    "battery": (16, 17)},
        actions=actions, goal=goal, position=pos.astype(np.float32), velocity=vel.astype(np.float32), yaw=yaw,
        reward=reward(pos, goal[:, :3], yaw, 0.0, vel, actions, yaw_enabled=False),
        meta={"code_version": "synthetic"},
    )  # fmt: skip


def flights(n: int, steps: int = 400, seed: int = 0) -> list[Episode]:
    return [flight(f"synthetic{i:03d}", steps, seed + i) for i in range(n)]
