"""The cheaper reads, queues and sums of the harness and the onboard loop give the very numbers of the
straightforward versions they replace."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from harness.fc.transport import LinkPipe
from harness.mocap.stream import MocapConfig, MocapStream
from harness.sim import Pose, Sim, Start
from harness.world import World, WorldConfig
from learner.onboard.control import CommandShaper, ControlLimits
from learner.onboard.frames import cage_to_ned, quat_mul
from learner.onboard.preprocess import quat_to_rotation, yaw_of, yaw_of_one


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


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_mocap_noise_is_the_per_body_draws(seed: int) -> None:
    cfg = MocapConfig(seed=seed, dropout_prob=0.2)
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


@settings(max_examples=300)
@given(st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4))
def test_yaw_of_one_is_yaw_of_to_the_bit(q: list[float]) -> None:
    for quat in (q, [0.0, 0.0, 0.0, 0.0], [1.0, q[1] * 1e-3, q[2] * 1e-3, q[3]]):
        assert yaw_of_one(*quat) == float(yaw_of(np.array(quat)))


@settings(max_examples=100)
@given(st.lists(st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4), min_size=1, max_size=20), st.booleans())
def test_command_shaper_is_numpys_moving_average_to_the_bit(subs: list[list[float]], yaw_enabled: bool) -> None:
    limits = ControlLimits(yaw_enabled=yaw_enabled)
    shaper = CommandShaper(limits)
    for k in range(len(subs)):
        recent = np.clip(np.array(subs[max(0, k + 1 - limits.smoothing) : k + 1]), -1.0, 1.0)
        if not yaw_enabled:
            recent[:, 2] = 0.0
        want = np.mean(recent, axis=0)
        roll, pitch, yaw, throttle = (1500 + 500 * want * limits.scale).round().astype(int).tolist()
        flown, pulses = shaper(np.array(subs[k]))
        assert np.array_equal(flown, want) and pulses == [roll, pitch, throttle, yaw]


@settings(max_examples=50)
@given(st.floats(30.0, 500.0), st.floats(0.0, 0.02), st.integers(1, 4))
def test_mocap_updated_only_when_due_sends_the_same_bytes(rate_hz: float, latency_s: float, every_ms: int) -> None:
    """The world hands the mocap a pose only when due() says a frame is to be captured or sent."""
    cfg = MocapConfig(rate_hz=rate_hz, latency_s=latency_s, seed=1)
    always, when_due = [], []
    a, b = MocapStream(always.append, cfg), MocapStream(when_due.append, cfg)
    for k in range(1, 300):
        pose = Pose(k * every_ms * 1e-3, (0.1 * math.sin(k / 9), 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        sent = a.update(pose)
        if b.due(pose.t_s):
            assert b.update(pose) == sent
        else:
            assert sent == []
    assert when_due == always and len(always) > 0


_f32 = st.floats(width=32, allow_nan=True) | st.sampled_from([0.0, -0.0, 1e-30])


@settings(max_examples=300)
@given(st.integers(0, 255), st.integers(0, 2**63), st.lists(_f32, min_size=14, max_size=14), st.integers(1, 255))
def test_mocap_packets_are_pymavlinks_to_the_byte(seq: int, t_us: int, v: list[float], system_id: int) -> None:
    """The stream's own packing of its two messages gives what pymavlink's encode and pack give."""
    from pymavlink.dialects.v20 import common as mavlink

    from harness.mocap.stream import _Packer

    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=197)
    mav.seq = seq
    q, (n, e, d), cov = v[:4], v[4:7], [v[7]] + [0.0] * 20
    want = mav.att_pos_mocap_encode(t_us, q, n, e, d, cov).pack(mav)
    assert _Packer(mavlink.MAVLink_att_pos_mocap_message, system_id, 197)(seq, t_us, *q, n, e, d, *cov) == want
    dist, kind = v[8], 2
    want = mav.landing_target_encode(t_us, 1, mavlink.MAV_FRAME_LOCAL_NED, 0.0, v[9], dist, 0.0, 0.0, n, e, d, q,
                                     kind, 1).pack(mav)  # fmt: skip
    got = _Packer(mavlink.MAVLink_landing_target_message, system_id, 197)(
        seq, t_us, 0.0, v[9], dist, 0.0, 0.0, 1, mavlink.MAV_FRAME_LOCAL_NED, n, e, d, *q, kind, 1
    )
    assert got == want


class _Datagrams:
    """A receiver's socket that hands over queued datagrams, then would block."""

    def __init__(self, datagrams: list[bytes]) -> None:
        self.datagrams = list(datagrams)

    def recv(self, n: int) -> bytes:
        if not self.datagrams:
            raise BlockingIOError
        return self.datagrams.pop(0)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.sampled_from(["mocap", "target", "heartbeat", "v1", "garbage"]), min_size=1, max_size=3),
            st.integers(0, 3000),  # time_usec, repeated times arrive out of order
            st.sampled_from(["whole", "flip", "cut", "tail"]),
            st.integers(0, 10_000),
        ),
        max_size=12,
    )
)
def test_mocap_receiver_reads_what_pymavlink_parses(datagrams) -> None:
    """Whatever arrives (whole packets, flipped bytes, cut or run-on datagrams, MAVLink 1, other messages), the
    receiver's own reading of whole packets gives the samples and counts that pymavlink's parser gives."""
    from pymavlink.dialects.v20 import common as mavlink

    from learner.onboard.drivers import mocap_receiver

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=197)
    q = [math.cos(0.3), 0.0, 0.1, math.sin(0.3)]
    sent = []
    for kinds, t_us, damage, where in datagrams:
        data = b""
        for kind in kinds:
            if kind == "mocap":
                data += mav.att_pos_mocap_encode(t_us, q, 0.1 * where, -0.2, -1.0, [math.nan] + [0.0] * 20).pack(mav)
            elif kind == "target":
                data += mav.landing_target_encode(t_us, 1, 1, 0.0, 0.0, 0.5, 0, 0, 0.3, where * 1e-3, 0.0, q, 2,
                                                  1).pack(mav)  # fmt: skip
            elif kind == "heartbeat":
                data += mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav)
            elif kind == "v1":
                data += mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav, force_mavlink1=True)
            else:
                data += bytes([where % 256, 253, 3])
            mav.seq = (mav.seq + 1) % 256
        if damage == "flip":
            data = data[: where % len(data)] + bytes([data[where % len(data)] ^ 0x10]) + data[where % len(data) + 1 :]
        elif damage == "cut":
            data = data[: where % len(data)] or data
        elif damage == "tail":
            data += data[: where % 7]
        sent.append(data)
    got = []
    for fast in (True, False):
        rx = mocap_receiver.MocapReceiver(port=0)
        rx._sock.close()
        rx._sock = _Datagrams(sent)
        whole = mocap_receiver._whole_packets
        if not fast:
            mocap_receiver._whole_packets = lambda data: None
        try:
            polls = rx.poll()
        finally:
            mocap_receiver._whole_packets = whole
        got.append((polls, rx.out_of_order, rx.bad_packets))
    assert got[0] == got[1]


@settings(max_examples=300)
@given(st.integers(-1, 256), st.binary(max_size=300), st.sampled_from("<>!?"))
def test_msp_v1_encoding_is_the_framed_one(cmd: int, payload: bytes, direction: str) -> None:
    """encode_v1 puts the bytes of encode(MspFrame(...)) on the wire, or refuses what encode refuses."""
    from learner.onboard.msp import MspFrame, encode, encode_v1

    try:
        want = encode(MspFrame(cmd, payload, direction))
    except ValueError as e:
        with pytest.raises(ValueError, match=re.escape(str(e))):
            encode_v1(cmd, payload, direction)
    else:
        assert encode_v1(cmd, payload, direction) == want


@settings(max_examples=200)
@given(
    st.lists(st.floats(0.0, 0.5), min_size=0, max_size=60),
    st.floats(0.0, 0.6),
    st.sampled_from(["imu_acc", "battery", "lidar"]),
)
def test_stream_window_is_the_scan_of_every_sample(gaps: list[float], t_end: float, name: str) -> None:
    """StreamBuffer.window, which looks from the newest sample back, takes what a scan of every kept sample takes."""
    from learner.onboard.streams import STREAMS, StreamBuffer
    from learner.timing import STEP_S

    spec = STREAMS[name]
    buf = StreamBuffer(spec)
    t = 0.0
    for k, gap in enumerate(gaps):
        t += gap * 0.05
        buf.push(t, np.full(spec.dims, float(k)))
    got, stale = buf.window(t_end)
    if spec.period_s > STEP_S:
        return  # slow streams take their newest sample, no window
    inside = [v for s, v in buf._samples if t_end - STEP_S < s <= t_end + 1e-9]
    assert stale == (len(inside) < max(1, spec.per_step // 2))
    if inside:
        inside = inside[-spec.per_step :]
        want = np.stack(inside + [inside[-1]] * (spec.per_step - len(inside)))
        assert np.array_equal(got, want)


@settings(max_examples=10, deadline=None)
@given(st.lists(st.floats(0.0, 0.05), min_size=1, max_size=12), st.integers(0, 3))
@example([0.00026125833677816964], 0)  # a wait of less than one step
def test_the_worlds_run_until_is_its_steps_one_by_one(waits: list[float], seed: int) -> None:
    """run_until steps on at once and hands the mocap a pose only when a frame is due; it must send the same
    datagrams at the same steps and leave the same physics as stepping one 2 kHz step at a time, however the
    waits fall."""

    def world(sent: list[tuple[float, bytes]]) -> World:
        w = World(WorldConfig(tof_enabled=False), Start(position_m=(0.3, -0.3, None)), seed=seed)
        w.mocap._send = lambda data: sent.append((w.time_s, data))
        return w

    fast_sent, slow_sent = [], []
    fast, slow = world(fast_sent), world(slow_sent)
    t = 0.0
    for wait in waits:
        t += wait
        fast.run_until(t)
        while slow.sim.time_s < fast.sim.time_s - 1e-9:  # the sim's clock: the FC's reads each step's start
            slow.step()
    assert fast.sim.time_s == slow.sim.time_s and fast.time_s == slow.time_s
    assert fast.sim.state() == slow.sim.state()
    assert fast_sent == slow_sent and len(fast_sent) == fast.mocap.frames_sent
    fast.close()
    slow.close()
