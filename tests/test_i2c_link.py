"""The ToF ring's I2C bus and XSHUT lines across processes (learner/onboard/drivers/i2c_link.py, harness/i2c/server.py):
the handshake, a NACK as OSError 121, a malformed frame, a dropped connection, the wire-time floor, and the
onboard ring driver booting and polling over the link."""

from __future__ import annotations

import errno
import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from smbus2 import i2c_msg

from harness.cage import euler_to_quat
from harness.i2c import EmulatedLines, I2CBus, I2CBusConfig
from harness.i2c.server import I2cServer
from harness.tof import TofRing
from learner.onboard.devices import DeviceConfig, EmulatedEndpoints, TofEndpoint, open_devices
from learner.onboard.drivers import i2c_link
from learner.onboard.drivers.i2c_link import HEADER, I2cLink, I2cLinkLost, frame
from learner.onboard.drivers.vl53l1x import TofRingDriver
from learner.onboard.gpio import OutputLines


class Recorder:
    """A bare device at `address` answering reads with 0xA5 and logging writes."""

    def __init__(self, address: int) -> None:
        self.address = address
        self.next_event_s = math.inf
        self.writes: list[bytes] = []

    def advance(self, t_s: float) -> None:
        pass

    def i2c_write(self, data: bytes, t_s: float) -> None:
        self.writes.append(data)

    def i2c_read(self, n: int, t_s: float) -> bytes:
        return b"\xa5" * n


@pytest.fixture
def served():
    bus = I2CBus()
    dev = Recorder(0x30)
    bus.attach(dev)
    lines = EmulatedLines(bus, 24)
    with I2cServer(bus, lines) as server:
        yield bus, lines, dev, server


def raw_client(server: I2cServer, hello: bool = True) -> socket.socket:
    sock = socket.create_connection((server.host, server.port), timeout=2.0)
    if hello:
        sock.sendall(frame(i2c_link.HELLO, bytes([i2c_link.VERSION]) + b"test"))
        kind, body = read_frame(sock)
        assert kind == i2c_link.HELLO_OK and body[0] == i2c_link.VERSION
    return sock


def read_frame(sock: socket.socket) -> tuple[int, bytes]:
    magic, kind, n = HEADER.unpack(i2c_link.recv_exact(sock, HEADER.size))
    assert magic == i2c_link.MAGIC
    return kind, i2c_link.recv_exact(sock, n) if n else b""


def error_of(body: bytes) -> tuple[int, str]:
    return struct.unpack(">H", body[:2])[0], body[2:].decode()


def closed(sock: socket.socket) -> bool:
    return sock.recv(1) == b""


# -- the handshake -------------------------------------------------------------------------------------
def test_the_handshake_tells_the_client_the_version_clock_and_lines(served):
    _bus, lines, _dev, server = served
    with I2cLink(server.host, server.port) as link:
        assert (link.server_version, link.clock_hz, link.line_count) == (1, 400_000, 24)
        link.lines().write(3, False)
        assert lines.read(3) is False
        assert isinstance(link.lines(), OutputLines)


def test_another_protocol_version_is_refused_and_the_connection_closed(served):
    server = served[3]
    sock = raw_client(server, hello=False)
    sock.sendall(frame(i2c_link.HELLO, bytes([2]) + b"future"))
    kind, body = read_frame(sock)
    code, message = error_of(body)
    assert kind == i2c_link.ERROR and code == errno.EPROTONOSUPPORT
    assert "version 2 not supported" in message and "speaks 1" in message
    assert closed(sock)


def test_a_client_of_another_version_fails_with_a_clear_error(served, monkeypatch):
    server = served[3]
    monkeypatch.setattr(i2c_link, "VERSION", 9)
    with pytest.raises(I2cLinkLost, match="version 9 not supported"):
        I2cLink(server.host, server.port)


def test_a_transaction_before_the_handshake_is_refused(served):
    server = served[3]
    sock = raw_client(server, hello=False)
    sock.sendall(frame(i2c_link.XFER, i2c_link.encode_xfer([(0x30, 0, b"\x00")])))
    kind, body = read_frame(sock)
    assert kind == i2c_link.ERROR and error_of(body)[0] == errno.EPROTO and "before the HELLO" in error_of(body)[1]
    assert closed(sock)


# -- errors on the bus -------------------------------------------------------------------------------
def test_a_nack_is_oserror_121_with_the_in_process_bus_message(served):
    bus, _lines, dev, server = served
    with pytest.raises(OSError) as local:
        bus.i2c_rdwr(i2c_msg.write(0x42, b"\x00\x01"))
    with I2cLink(server.host, server.port) as link:
        with pytest.raises(OSError) as remote:
            link.i2c_rdwr(i2c_msg.write(0x42, b"\x00\x01"), i2c_msg.read(0x42, 2))
        assert not isinstance(remote.value, ConnectionError)
        assert remote.value.errno == errno.EREMOTEIO == 121
        assert str(remote.value) == str(local.value)  # "[Errno 121] Remote I/O error (no ACK from 0x42)"
        rd = i2c_msg.read(0x30, 3)  # the link goes on after a NACK
        link.i2c_rdwr(i2c_msg.write(0x30, b"\x01\x02"), rd)
        assert bytes(rd) == b"\xa5\xa5\xa5" and dev.writes[-1] == b"\x01\x02"


def test_a_nack_part_way_leaves_the_messages_before_it_done(served):
    _bus, _lines, dev, server = served
    with I2cLink(server.host, server.port) as link, pytest.raises(OSError, match="no ACK from 0x42"):
        link.i2c_rdwr(i2c_msg.write(0x30, b"\x07"), i2c_msg.write(0x42, b"\x08"))
    assert dev.writes == [b"\x07"]


def test_what_i2c_dev_refuses_is_einval_on_the_host(served):
    server = served[3]
    with I2cLink(server.host, server.port) as link:
        for msgs in ([], [i2c_msg.write(0x30, b"")] * 43, [i2c_msg.write(0x30, bytes(8193))]):
            with pytest.raises(OSError) as e:
                link.i2c_rdwr(*msgs)
            assert e.value.errno == errno.EINVAL
        assert server.transactions == 0  # refused before anything reached the wire
        assert link.read_byte_data(0x30, 0x10) == 0xA5  # and the link is fine


# -- malformed frames ----------------------------------------------------------------------------------
def test_a_frame_with_bad_magic_is_answered_eproto_and_closed(served):
    server = served[3]
    sock = raw_client(server)
    sock.sendall(b"XX\x02\x00\x00\x00\x00")
    kind, body = read_frame(sock)
    code, message = error_of(body)
    assert kind == i2c_link.ERROR and code == errno.EPROTO and "magic" in message
    assert closed(sock)


def test_a_frame_over_the_size_limit_is_answered_eproto_and_closed(served):
    server = served[3]
    sock = raw_client(server)
    sock.sendall(HEADER.pack(i2c_link.MAGIC, i2c_link.XFER, i2c_link.MAX_PAYLOAD + 1))
    kind, body = read_frame(sock)
    assert kind == i2c_link.ERROR and "at most" in error_of(body)[1]
    assert closed(sock)


@pytest.mark.parametrize(
    ("payload", "says"),
    [
        (b"", "without a message count"),
        (bytes([1, 0x00]), "header cut short"),
        (bytes([1]) + struct.pack(">HHH", 0x30, 0, 4) + b"\x01", "4 bytes to write, 1 sent"),
        (bytes([1]) + struct.pack(">HHH", 0x30, 1, 2) + b"\x00", "1 bytes left over"),
        (bytes([1]) + struct.pack(">HHH", 0x30, 0x10, 0), "flags 0x0010 not supported"),
    ],
)
def test_a_malformed_transaction_is_answered_and_the_link_stays_up(served, payload, says):
    server = served[3]
    sock = raw_client(server)
    sock.sendall(frame(i2c_link.XFER, payload))
    kind, body = read_frame(sock)
    assert kind == i2c_link.ERROR and says in error_of(body)[1]
    sock.sendall(frame(i2c_link.GPIO, bytes([0, 1])))
    assert read_frame(sock) == (i2c_link.GPIO_OK, b"")
    sock.sendall(frame(0x55, b""))
    kind, body = read_frame(sock)
    assert kind == i2c_link.ERROR and "unknown frame type 0x55" in error_of(body)[1]


def test_a_malformed_reply_is_a_lost_link_for_the_client():
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def serve():
        conn, _ = listener.accept()
        i2c_link.recv_exact(conn, HEADER.size + 2)  # HELLO: version and "x"
        conn.sendall(b"garbage")
        conn.close()

    threading.Thread(target=serve, daemon=True).start()
    with pytest.raises(I2cLinkLost, match="malformed reply header"):
        I2cLink("127.0.0.1", port, name="x")
    listener.close()


# -- a dropped connection ----------------------------------------------------------------------------
def test_a_dropped_connection_is_a_clear_connection_error_and_stays_down(served):
    server = served[3]
    link = I2cLink(server.host, server.port)
    assert link.read_byte_data(0x30, 0) == 0xA5
    server.drop()
    with pytest.raises(I2cLinkLost) as e:
        link.read_byte_data(0x30, 0)
    assert isinstance(e.value, ConnectionError) and isinstance(e.value, OSError)
    assert f"I2C link {server.endpoint} lost" in str(e.value)
    t0 = time.monotonic()
    with pytest.raises(I2cLinkLost, match="lost"):
        link.lines().write(0, True)
    assert time.monotonic() - t0 < 0.05  # at once, no waiting on a dead socket


def test_a_silent_server_is_a_lost_link_after_the_timeout():
    listener = socket.create_server(("127.0.0.1", 0))
    with pytest.raises(I2cLinkLost, match=r"no reply within 0\.2 s"):
        I2cLink("127.0.0.1", listener.getsockname()[1], timeout_s=0.2)
    listener.close()


def test_no_server_is_a_lost_link_naming_the_endpoint():
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    listener.close()
    with pytest.raises(I2cLinkLost, match=f"tcp:127.0.0.1:{port}: cannot connect"):
        I2cLink("127.0.0.1", port)


# -- the wire time -----------------------------------------------------------------------------------
messages = st.lists(st.tuples(st.booleans(), st.integers(0, 96)), min_size=1, max_size=4)


@settings(max_examples=25, deadline=None)
@given(messages)
def test_a_transaction_completes_no_sooner_than_its_wire_time(msgs):
    bus = I2CBus()
    bus.attach(Recorder(0x30))
    with I2cServer(bus, EmulatedLines(bus, 24)) as server, I2cLink(server.host, server.port) as link:
        built = [i2c_msg.read(0x30, max(n, 1)) if rd else i2c_msg.write(0x30, bytes(n)) for rd, n in msgs]
        bits = sum(10 + 9 * m.len for m in built) + 1  # START + address each, 9 a byte, one STOP
        wire_s = bits / 400_000
        t0 = time.perf_counter()
        link.i2c_rdwr(*built)
        took = time.perf_counter() - t0
        assert server.wire_s == pytest.approx(wire_s)
        assert took >= wire_s


def test_without_the_floor_a_long_transaction_answers_sooner_than_its_wire_time():
    bus = I2CBus(I2CBusConfig(clock_hz=1_000))  # 1 kHz: 8 kB take 74 s on the wire
    bus.attach(Recorder(0x30))
    server = I2cServer(bus, EmulatedLines(bus, 24), wire_floor=False)
    with server, I2cLink(server.host, server.port) as link:
        t0 = time.perf_counter()
        link.i2c_rdwr(i2c_msg.write(0x30, bytes(8192)))
        assert time.perf_counter() - t0 < 5.0 < server.wire_s


# -- the device file and the ring driver over the link ------------------------------------------------
def test_the_device_file_names_a_tcp_bus_without_gpio_pins():
    DeviceConfig(tof=TofEndpoint(bus="tcp:127.0.0.1:5000"))
    with pytest.raises(ValueError, match=r"tof\.bus"):
        DeviceConfig(tof=TofEndpoint(bus="tcp:nowhere"))


def test_the_ring_driver_boots_and_polls_over_the_link_and_flags_a_lost_link():
    bus = I2CBus(I2CBusConfig(realtime=True))  # the bus clock follows the wall clock, as the driver sleeps
    lines = EmulatedLines(bus, 24)
    ring = TofRing(bus, lines, seed=1)
    ring.set_pose((0.3, -0.2, 0.5), euler_to_quat(0.0, 0.0, 0.0))
    with I2cServer(bus, lines) as server:
        cfg = DeviceConfig(tof=TofEndpoint(bus=server.endpoint))  # the FC and the mocap stay emulated here
        devices = open_devices(cfg, EmulatedEndpoints(serial=object(), mocap_port=0))
        devices.mocap.close()
        assert isinstance(devices.i2c, I2cLink) and isinstance(devices.xshut, OutputLines)
        driver = TofRingDriver(devices.i2c, devices.xshut, ring.layout, devices.sleep)
        driver.boot()
        driver.start()
        assert [s.address for s in ring.sensors] == list(driver.addresses)
        time.sleep(0.08)
        first = driver.poll()
        assert first.answering.all() and first.fresh.any() and not driver.faults
        assert np.nanmin(first.ranges_m) > 0.0
        server.drop()
        lost = driver.poll()  # no exception: every part flagged, as parts that stop answering are
        assert not lost.answering.any() and np.isnan(lost.ranges_m).all()
        assert len(driver.faults) == 24 and "lost" in driver.faults[0].reason
