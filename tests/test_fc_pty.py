"""Outside clients on real endpoints: pyserial over the pty arms the FC and reads attitude; a TCP socket too."""

from __future__ import annotations

import socket
import struct
import threading
import time

import serial

from harness.fc.board import Board
from harness.fc.transport import PtyPort, TcpPort
from harness.sim import Sim, SimConfig, Start
from learner.onboard.msp import MspFrame, MspParser, encode
from learner.onboard.msp import commands as c


def run_board(port) -> tuple[Board, threading.Event, threading.Thread]:
    sim = Sim(SimConfig(dt_s=0.0005))
    sim.reset(Start())
    board = Board(sim, port=port)
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            for _ in range(20):
                board.step()
            time.sleep(0.0005)  # let the client thread run; the FC is faster than real time here

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    return board, stop, t


def ask(write, read, cmd: int, payload: bytes = b"") -> MspFrame:
    parser = MspParser(directions=">!", max_payload=0xFFFF, jumbo=True)
    write(encode(MspFrame(cmd, payload)))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        for f in parser.feed(read()):
            if f.cmd == cmd:
                return f
    raise AssertionError(f"no reply to {cmd}")


def test_pyserial_client_arms_and_reads_attitude() -> None:
    port = PtyPort()
    board, stop, t = run_board(port)
    try:
        with serial.Serial(port.path, 115200, timeout=0.01) as ser:

            def read() -> bytes:
                return ser.read(256)

            assert ask(ser.write, read, c.MSP_FC_VARIANT).payload == b"BTFL"
            rc_low = struct.pack("<8H", 1500, 1500, 1000, 1500, 1000, 1500, 1500, 1500)
            rc_arm = struct.pack("<8H", 1500, 1500, 1000, 1500, 1900, 1500, 1500, 1500)
            while board.time_s < 5.5:  # boot grace and calibration, in FC time
                ask(ser.write, read, c.MSP_SET_RAW_RC, rc_low)
            for _ in range(5):
                ask(ser.write, read, c.MSP_SET_RAW_RC, rc_arm)
            status = ask(ser.write, read, c.MSP_STATUS).payload
            assert struct.unpack_from("<I", status, 6)[0] & 1  # ARM box flag: armed
            roll, pitch, yaw = struct.unpack("<3h", ask(ser.write, read, c.MSP_ATTITUDE).payload)
            assert abs(roll) < 30 and abs(pitch) < 30 and 0 <= yaw < 360
    finally:
        stop.set()
        t.join()
        port.close()


def test_tcp_client_like_sitl() -> None:
    port = TcpPort(0)  # any free port
    _board, stop, t = run_board(port)
    try:
        with socket.create_connection(port.address, timeout=5) as s, socket.create_connection(port.address) as extra:
            s.settimeout(0.01)

            def read() -> bytes:
                try:
                    return s.recv(256)
                except TimeoutError:
                    return b""

            assert ask(s.sendall, read, c.MSP_API_VERSION).payload == bytes((0, 1, 40))
            extra.settimeout(2)
            assert extra.recv(16) == b""  # a second client is closed, as Betaflight SITL does
    finally:
        stop.set()
        t.join()
        port.close()
