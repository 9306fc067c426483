"""The emulated I2C bus and its XSHUT lines served over TCP, for an onboard program in another process.

The protocol is learner/onboard/drivers/i2c_link.py's (framing, version handshake, one exchange per
transaction, ERROR replies); this is its server side. One client at a time, served on a thread of its own;
every transaction and line change takes `lock`, the lock the harness holds while it steps the world, so the
bus and its devices never see two threads at once.

Wire time: a transaction's reply leaves no sooner than its wire time on the bus (the bus's own `busy_s`
accounting, plus its per-transaction host overhead) after its request arrived, so in real time the far side
never sees a transaction complete earlier than the emulated 400 kHz bus allows. `wire_floor=False` answers at
once (tests of the protocol alone).

Errors: a NACK (or any OSError the bus raises) is an ERROR reply with the bus's errno and message, so the
client raises the same OSError(121, ...) a caller of the in-process bus sees. A malformed frame is answered
with ERROR EPROTO saying what was wrong; where the framing itself is lost (bad magic, a length over
MAX_PAYLOAD, a frame before the handshake) the server then closes the connection and waits for the next.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import struct
import threading
import time
from collections.abc import Callable

from harness.i2c.bus import I2C_RDWR_IOCTL_MAX_MSGS, I2C_RDWR_MAX_MSG_LEN, I2CBus
from harness.i2c.gpio import EmulatedLines
from learner.onboard.drivers.i2c_link import (
    ERROR,
    GPIO,
    GPIO_OK,
    HEADER,
    HELLO,
    HELLO_OK,
    I2C_M_RD,
    MAGIC,
    MAX_PAYLOAD,
    MSG_HEADER,
    VERSION,
    XFER,
    XFER_OK,
    error_payload,
    frame,
    recv_exact,
)


class Malformed(Exception):
    """A request that cannot be parsed; `fatal` when the framing is lost and the connection must close."""

    def __init__(self, why: str, fatal: bool = False, code: int = errno.EPROTO) -> None:
        super().__init__(why)
        self.fatal = fatal
        self.code = code


def parse_xfer(body: bytes) -> list[tuple[int, bool, bytes | int]]:
    """XFER's payload as I2CBus.transfer's plan; Malformed (EPROTO) or, for what i2c-dev refuses, EINVAL."""
    if not body:
        raise Malformed("XFER without a message count")
    count, at, plan = body[0], 1, []
    if not 1 <= count <= I2C_RDWR_IOCTL_MAX_MSGS:
        raise Malformed(f"I2C_RDWR of {count} messages: 1 to {I2C_RDWR_IOCTL_MAX_MSGS}", code=errno.EINVAL)
    for k in range(count):
        if at + MSG_HEADER.size > len(body):
            raise Malformed(f"XFER message {k} of {count}: header cut short at byte {at} of {len(body)}")
        addr, flags, n = MSG_HEADER.unpack_from(body, at)
        at += MSG_HEADER.size
        if flags & ~I2C_M_RD:
            raise Malformed(
                f"XFER message {k}: flags 0x{flags:04x} not supported (only I2C_M_RD)", code=errno.EOPNOTSUPP
            )
        if n > I2C_RDWR_MAX_MSG_LEN:
            raise Malformed(f"I2C_RDWR message of {n} bytes: at most {I2C_RDWR_MAX_MSG_LEN}", code=errno.EINVAL)
        if flags & I2C_M_RD:
            plan.append((addr, True, n))
        else:
            if at + n > len(body):
                raise Malformed(f"XFER message {k}: {n} bytes to write, {len(body) - at} sent")
            plan.append((addr, False, body[at : at + n]))
            at += n
    if at != len(body):
        raise Malformed(f"XFER of {count} messages: {len(body) - at} bytes left over")
    return plan


class I2cServer:
    """Serves `bus` and `lines` at tcp:HOST:PORT (port 0: any free one; see `endpoint`)."""

    def __init__(
        self,
        bus: I2CBus,
        lines: EmulatedLines,
        lock: threading.Lock | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        wire_floor: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus, self.lines = bus, lines
        self.line_count = len(lines._levels)
        self.lock = lock or threading.Lock()
        self.wire_floor = wire_floor
        self._clock = clock
        self._listener = socket.create_server((host, port))
        self.host, self.port = self._listener.getsockname()[:2]
        self.transactions = 0
        self.wire_s = 0.0  # the wire time of every transaction served
        self.late_s = 0.0  # the worst time a reply left after its floor (the host's own lag)
        self.errors: list[str] = []  # the ERROR replies sent, in order
        self._conn: socket.socket | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="i2c-server", daemon=True)

    @property
    def endpoint(self) -> str:
        return f"tcp:{self.host}:{self.port}"

    def start(self) -> I2cServer:
        self._thread.start()
        return self

    def __enter__(self) -> I2cServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def drop(self) -> None:
        """Cut the current connection (a pulled cable, a crashed harness: for tests of the far side)."""
        conn = self._conn
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self._closed = True
        self.drop()
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)
        self._listener.close()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    # -- serving -----------------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conn = conn
            try:
                self._session(conn)
            except OSError:
                pass  # the client went away
            finally:
                self._conn = None
                conn.close()

    def _error(self, conn: socket.socket, code: int, message: str) -> None:
        self.errors.append(f"[{errno.errorcode.get(code, code)}] {message}")
        conn.sendall(frame(ERROR, error_payload(code, message)))

    def _session(self, conn: socket.socket) -> None:
        greeted = False
        while True:
            header = recv_exact(conn, HEADER.size)
            if not header:
                return
            t_recv = self._clock()
            try:
                magic, kind, n = HEADER.unpack(header)
                if magic != MAGIC:
                    raise Malformed(f"malformed frame: magic {magic!r}, expected {MAGIC!r}", fatal=True)
                if n > MAX_PAYLOAD:
                    raise Malformed(f"malformed frame: payload of {n} bytes, at most {MAX_PAYLOAD}", fatal=True)
                body = recv_exact(conn, n) if n else b""
                if n and len(body) != n:
                    return
                if not greeted:
                    if kind != HELLO:
                        raise Malformed(f"frame type 0x{kind:02x} before the HELLO handshake", fatal=True)
                    if not body or body[0] != VERSION:
                        version = body[0] if body else None
                        raise Malformed(f"protocol version {version} not supported: this server speaks {VERSION}",
                                        fatal=True, code=errno.EPROTONOSUPPORT)  # fmt: skip
                    greeted = True
                    conn.sendall(frame(HELLO_OK, struct.pack(">BIB", VERSION, round(self.bus.config.clock_hz),
                                                             self.line_count)))  # fmt: skip
                elif kind == XFER:
                    self._xfer(conn, parse_xfer(body), t_recv)
                elif kind == GPIO:
                    self._gpio(conn, body)
                else:
                    raise Malformed(f"unknown frame type 0x{kind:02x}")
            except Malformed as e:
                self._error(conn, e.code, str(e))
                if e.fatal:
                    return

    def _xfer(self, conn: socket.socket, plan: list, t_recv: float) -> None:
        with self.lock:
            before = self.bus.busy_s
            try:
                reply, failed = frame(XFER_OK, b"".join(self.bus.transfer(plan))), None
            except OSError as e:
                reply, failed = None, e
            wire = self.bus.busy_s - before + self.bus.config.transaction_overhead_s
        self.transactions += 1
        self.wire_s += wire
        if self.wire_floor:
            delay = t_recv + wire - self._clock()
            if delay > 0:
                time.sleep(delay)
            else:
                self.late_s = max(self.late_s, -delay)
        if failed is not None:
            code = failed.errno or errno.EIO
            self._error(conn, code, failed.strerror or os.strerror(code))
        else:
            conn.sendall(reply)

    def _gpio(self, conn: socket.socket, body: bytes) -> None:
        if len(body) != 2 or body[1] not in (0, 1):
            raise Malformed(f"GPIO payload {body.hex() or 'empty'}: expected line u8 and level 0 or 1")
        line, level = body
        if line >= self.line_count:
            raise Malformed(f"GPIO line {line} does not exist (0..{self.line_count - 1})", code=errno.EINVAL)
        with self.lock:
            self.lines.write(line, bool(level))
        conn.sendall(frame(GPIO_OK))
