"""The harness's cheaper reads and queues give the very numbers of the straightforward versions they replace."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.fc.transport import LinkPipe
from harness.mocap.stream import MocapConfig, MocapStream
from harness.sim import Pose, Sim, Start
from learner.frames import cage_to_ned, quat_mul
from learner.preprocess import quat_to_rotation, yaw_of


def test_pose_is_state_in_part() -> None:
    sim = Sim()
    sim.reset(Start(position_m=(0.3, -0.2, 1.0), rpy_rad=(0.1, -0.2, 2.5), velocity_mps=(0.5, 0.1, 0.2),
                    body_rates_rps=(1.0, -2.0, 3.0), rotor_speed_rad_s=sim.hover_rotor_speed()))  # fmt: skip
    rng = np.random.default_rng(0)
    for _ in range(2000):
        sim.step(tuple(rng.uniform(0.3, 0.5, 4)))
        s = sim.state()
        assert sim.pose() == (s.t_s, s.position_m, s.quaternion)


@settings(max_examples=200)
@given(st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4), st.integers(1, 5))
def test_yaw_of_is_the_rotation_matrix_yaw(q: list[float], n: int) -> None:
    for quats in (np.array(q), np.tile(q, (n, 1)), np.zeros(4)):
        r = quat_to_rotation(quats)
        assert np.array_equal(yaw_of(quats), np.arctan2(r[..., 1, 0], r[..., 0, 0]))


@settings(max_examples=100)
@given(st.lists(st.tuples(st.floats(0.0, 0.01), st.binary(max_size=30)), max_size=12))
def test_pipe_delivers_each_byte_one_byte_time_after_the_last(steps: list[tuple[float, bytes]]) -> None:
    clock = [0.0]
    pipe = LinkPipe(lambda: clock[0])
    byte_time = 10.0 / 115200
    arrivals: list[tuple[float, int]] = []  # the wire, byte by byte
    busy = 0.0
    got, want = b"", b""
    for dt, data in steps:
        clock[0] += dt
        pipe.write(data)
        t = max(clock[0], busy)
        for b in data:
            t += byte_time
            arrivals.append((t, b))
        busy = t
        got += pipe.fc_port.poll()
        want += bytes(b for t, b in arrivals if t <= clock[0])
        arrivals = [(t, b) for t, b in arrivals if t > clock[0]]
        assert got == want


def test_mocap_noise_is_the_per_body_draws() -> None:
    cfg = MocapConfig(seed=3, dropout_prob=0.2)
    sent: list[bytes] = []
    stream = MocapStream(sent.append, cfg)
    rng = np.random.default_rng(cfg.seed)
    position, quaternion = (0.3, -0.2, 1.1), (math.cos(0.2), 0.0, 0.0, math.sin(0.2))
    for k in range(40):  # one update per frame time: each captures one frame, sent at the next
        stream.update(Pose(k / cfg.rate_hz, position, quaternion))
        captured = stream._queue[-1][1]
        # The drone's pose as drawn with separate normal draws and np.linalg.norm.
        dp = rng.normal(0.0, cfg.position_noise_m, 3)
        v = rng.normal(0.0, cfg.angle_noise_rad, 3)
        dropped = rng.random() < cfg.dropout_prob
        angle = float(np.linalg.norm(v))
        s = math.sin(angle / 2) / angle
        dq = (math.cos(angle / 2), float(v[0] * s), float(v[1] * s), float(v[2] * s))
        want = None if dropped else cage_to_ned(tuple(np.asarray(position) + dp), quat_mul(dq, quaternion))
        assert captured.drone == want
        rng.normal(0.0, cfg.position_noise_m, 3), rng.normal(0.0, cfg.angle_noise_rad, 3), rng.random()  # marker
