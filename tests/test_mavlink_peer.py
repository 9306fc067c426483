"""The mocap relay as a MAVLink peer: sequence numbers per link, a 1 Hz HEARTBEAT, configurable ids, and no
lost packets by pymavlink's own counter (mavutil's mav_loss, which MAVProxy's link status is built on)."""

from __future__ import annotations

import itertools
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from harness.mocap import MocapConfig, MocapStream, UdpSender
from harness.sim import SimState


def state(t: float) -> SimState:
    zero = (0.0, 0.0, 0.0)
    return SimState(t, (0.2, -0.3, 0.9), zero, (1.0, 0.0, 0.0, 0.0), zero, zero, zero, (0.0,) * 4, 16.0, 0.0, 0.0,
                    1.0, 0.0)  # fmt: skip


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_60_s_stream_over_udp_shows_no_lost_packets_to_pymavlink():
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    sender = UdpSender("127.0.0.1", port)
    stream = MocapStream(sender, MocapConfig(dropout_prob=0.1, seed=3))  # dropouts leave fewer packets, no gaps
    stream.set_marker((1.0, 0.5, 0.0))
    received: list = []

    def drain() -> None:
        while (m := conn.recv_match(blocking=False)) is not None:
            received.append(m)

    try:
        dt = 1 / 240
        for k in range(round(60.0 / dt) + 1):  # 60 s of simulated time, as fast as the CPU goes
            stream.update(state(k * dt))
            if k % 8 == 0:
                drain()  # keep the socket's buffer from overflowing (a kernel drop is not the sender's loss)
        for _ in range(50):
            drain()
    finally:
        sender.close()
    types = [m.get_type() for m in received]
    assert stream.frames_sent == 7200
    assert types.count("HEARTBEAT") == 61  # at 0, 1, ..., 60 s
    assert len(received) > 7200 * 2 * 0.85
    assert conn.mav_loss == 0, f"pymavlink counts {conn.mav_loss} lost over {conn.mav_count} messages"
    assert conn.mav_count == len(received)
    assert conn.packet_loss() == 0.0
    conn.close()


def test_sequence_numbers_advance_by_one_per_packet_across_types_and_wrap():
    packets: list[bytes] = []
    stream = MocapStream(packets.append, MocapConfig())
    for k in range(600):
        stream.update(state(k / 240))
    parser = mavlink.MAVLink(None)
    msgs = [m for p in packets for m in parser.parse_buffer(p) or []]
    seqs = [m.get_seq() for m in msgs]
    assert len(msgs) > 256  # wraps at least once
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
    assert seqs[0] == 0


def test_heartbeat_goes_out_once_a_second_of_stream_time_with_a_component_type():
    sent: list[tuple[float, bytes]] = []
    clock = [0.0]
    stream = MocapStream(lambda b: sent.append((clock[0], b)), MocapConfig())
    for k in range(round(10.5 / 0.0005)):
        clock[0] = k * 0.0005
        stream.update(state(clock[0]))
    parser = mavlink.MAVLink(None)
    beats = [(t, m) for t, p in sent for m in parser.parse_buffer(p) or [] if m.get_type() == "HEARTBEAT"]
    times = [t for t, _ in beats]
    assert len(beats) == 11
    for n, t in enumerate(times):  # in the first datagram at or after n s: within one frame and the latency
        assert n <= t <= n + 1 / 120 + MocapConfig.latency_s + 1e-9
    hb = beats[0][1]
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER  # a component, which pymavlink does not take for a vehicle
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert hb.mavlink_version == 3


@settings(max_examples=20, deadline=None)
@given(system_id=st.integers(1, 255), component_id=st.integers(1, 255))
def test_system_and_component_ids_are_configurable(system_id, component_id):
    packets: list[bytes] = []
    stream = MocapStream(packets.append, MocapConfig(system_id=system_id, component_id=component_id))
    for k in range(20):
        stream.update(state(k / 240))
    msgs = mavlink.MAVLink(None).parse_buffer(b"".join(packets))
    assert len(msgs) >= 3
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(system_id, component_id)}


@pytest.mark.parametrize("ids", [{"system_id": 0}, {"component_id": 0}, {"system_id": 256}, {"component_id": -1}])
def test_ids_outside_1_to_255_are_refused(ids):
    with pytest.raises(ValueError, match=r"1\.\.255"):
        MocapConfig(**ids)
