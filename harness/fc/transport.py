"""The FC's serial port, three ways: an in-process pipe clocked by the sim, a pseudo-terminal, and TCP.

All three give the FC a SerialPort (poll / write). The pipe models the UART's bit time (8N1: 10 bits a byte), so
a client that asks for more than 115200 baud can carry sees its replies come late, as on the real link. The pty
and TCP ports run in wall-clock time for outside programs; there the OS moves the bytes.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import tty
from bisect import bisect_right
from collections.abc import Callable
from itertools import accumulate, repeat

from harness.fc.betaflight import SerialPort


class _TimedQueue:
    """Bytes in flight one way: each byte arrives one byte time after the previous one finished."""

    def __init__(self, byte_time_s: float) -> None:
        self.byte_time_s = byte_time_s
        self._arrivals: list[float] = []  # when each byte in flight arrives, in order
        self._bytes = bytearray()
        self._busy_until = 0.0

    def send(self, data: bytes, now_s: float) -> None:
        # Byte by byte, one byte time added to the last arrival (accumulate adds in that order).
        arrivals = list(accumulate(repeat(self.byte_time_s, len(data)), initial=max(now_s, self._busy_until)))
        self._busy_until = arrivals[-1]
        self._arrivals += arrivals[1:]
        self._bytes += data

    def receive(self, now_s: float) -> bytes:
        arrivals = self._arrivals
        if not arrivals or arrivals[0] > now_s:  # the FC polls at 1 kHz; most polls find nothing arrived
            return b""
        n = bisect_right(arrivals, now_s)
        out = bytes(self._bytes[:n])
        del arrivals[:n], self._bytes[:n]
        return out


class LinkPipe:
    """An in-process UART between a client and the FC, in lockstep with the sim.

    `clock` returns the FC's time in seconds. The client side is write()/read(); the FC side is `fc_port`.
    """

    def __init__(self, clock: Callable[[], float], baudrate: int = 115200) -> None:
        self._clock = clock
        byte_time = 10.0 / baudrate
        self._to_fc = _TimedQueue(byte_time)
        self._to_client = _TimedQueue(byte_time)
        self.fc_port = _PipeFcSide(self)

    def write(self, data: bytes) -> None:
        """Client -> FC: starts on the wire now (or when the previous bytes are out)."""
        self._to_fc.send(data, self._clock())

    def read(self) -> bytes:
        """FC -> client: every byte that has fully arrived by now."""
        return self._to_client.receive(self._clock())


class _PipeFcSide(SerialPort):
    def __init__(self, pipe: LinkPipe) -> None:
        self._pipe = pipe

    def poll(self) -> bytes:
        return self._pipe._to_fc.receive(self._pipe._clock())

    def write(self, data: bytes) -> None:
        self._pipe._to_client.send(data, self._pipe._clock())


class PtyPort(SerialPort):
    """A pseudo-terminal: `path` is the slave device a client opens with pyserial, like /dev/ttyAMA0."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: bytes pass as on a UART
        os.set_blocking(self._master, False)
        # Our own slave fd stays open so the master never sees a hang-up between clients.
        self.path = os.ttyname(self._slave)

    def poll(self) -> bytes:
        try:
            return os.read(self._master, 4096)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> None:
        # Nobody reading and the pty buffer full: the bytes are lost, as a UART's would be.
        with contextlib.suppress(BlockingIOError):
            os.write(self._master, data)

    def close(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class TcpPort(SerialPort):
    """Betaflight SITL's UART-over-TCP: one client at a time on the port; a second one is closed at once."""

    def __init__(self, port: int = 5761, host: str = "127.0.0.1") -> None:
        self._server = socket.create_server((host, port), reuse_port=False)
        self._server.setblocking(False)
        self.address = self._server.getsockname()[:2]
        self._client: socket.socket | None = None

    def poll(self) -> bytes:
        self._accept()
        if self._client is None:
            return b""
        try:
            data = self._client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:  # peer closed
            self._drop()
        return data

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._server.accept()
            except BlockingIOError:
                return
            if self._client is None:
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._client = conn
            else:
                conn.close()

    def _drop(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def write(self, data: bytes) -> None:
        if self._client is None:
            return
        try:
            self._client.sendall(data)
        except BlockingIOError:
            pass  # the client is not reading: bytes lost, as on a UART
        except OSError:
            self._drop()

    def close(self) -> None:
        self._drop()
        self._server.close()
