"""Betaflight 3.5.7's SITL as the drone's flight controller: the user's binary, its UDP state/PWM packets and
its MSP over TCP, in lockstep with the sim through the time shim, or on the wall clock without it.

What 3.5.7's SITL target (src/main/target/SITL/target.c, target.h, udplink.c) exchanges, as used here:
- state in: one `fdm_packet` datagram to UDP 9003, 17 little-endian doubles: timestamp (s), IMU angular
  velocity (rad/s, FRD body: the SITL feeds the gyro +x, -y, -z times 16.4 LSB/(deg/s)), linear acceleration
  (m/s^2: the SITL feeds the accelerometer its negation times 256/9.80665), the orientation quaternion (w, x,
  y, z; with SKIP_IMU_CALC the SITL's attitude is this quaternion, roll = phi, pitch = -theta, yaw = psi of the
  NED/FRD Euler angles), velocity (m/s, earth NED) and position (m, NED). 3.5.7 has no pressure field (later
  SITLs added one); it reads neither velocity nor position.
- PWM out: one `servo_packet` (4 floats) to 127.0.0.1:9002 per state packet, from the PID loop's motor write:
  (motor - mincommand) / 1000 for each motor, in the order [M2, M3, M4, M1] (its Gazebo remap).
- MSP: UARTn on TCP 5760+n (UART1: 5761), through the dyad library in a thread of its own.
- time: clock_gettime(CLOCK_MONOTONIC), scaled by the ratio of packet timestamps to wall time between packets;
  the main loop sleeps 50 us (nanosleep) after each scheduler() call.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from harness.fc.betaflight import PID_LOOP_US, SerialPort
from harness.fc.config import FcConfig
from harness.fc_sitl.timeshim import TimePage, build_shim, cache_dir
from harness.sim import Sim

FDM = struct.Struct("<17d")
SERVO = struct.Struct("<4f")
FT = 0.3048
G = 9.80665
ENV = "FLYHIL_SITL"
BUILD_HINT = (
    "build Betaflight 3.5.7's SITL (docs/sitl.md: make TARGET=SITL ARM_SDK_DIR=/tmp EXTRA_FLAGS=-fcommon) "
    f"and pass --sitl PATH or set {ENV}"
)
# SITL motor slot -> the sim's M1..M4: the servo packet holds [M2, M3, M4, M1].
SERVO_TO_MOTOR = (3, 0, 1, 2)


def sitl_path(path: str | os.PathLike | None = None) -> Path:
    """The SITL binary from the option or $FLYHIL_SITL; ValueError saying how to get one."""
    p = path or os.environ.get(ENV)
    if not p:
        raise ValueError(f"no SITL binary: {BUILD_HINT}")
    p = Path(p).expanduser()
    if not (p.is_file() and os.access(p, os.X_OK)):
        raise ValueError(f"SITL binary {p} is not an executable file: {BUILD_HINT}")
    return p


def euler_to_quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (NED/FRD) to (w, x, y, z)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)  # fmt: skip


def fdm_packet(sim: Sim, timestamp_s: float) -> bytes:
    """The sim's state as 3.5.7's fdm_packet. The gyro is the FRD body rate, so the SITL's gyro reads FLU as the
    emulated ICM-20602 does. The accelerometer field is (-fx, fy, fz) of the FRD specific force, so that after
    the SITL's negation its accelerometer reads the FLU specific force, as the emulated chip does (3.5.7's
    SITL negates all three axes, which for a Gazebo FRD input would flip x against a real board's)."""
    lat, lon, h, ve, vn, vd, phi, theta, psi, p, q, r, ax, ay, az = [read() for read in sim._reads[:15]]
    rf = sim._radius_ft * FT
    w, x, y, z = euler_to_quat(phi, theta, psi)
    return FDM.pack(timestamp_s, p, q, r, -ax * FT, ay * FT, az * FT, w, x, y, z, vn * FT, ve * FT, vd * FT,
                    lat * rf, lon * rf, -h * FT)  # fmt: skip


def motors_from_servo(data: bytes) -> tuple[float, float, float, float]:
    s = SERVO.unpack(data)
    return tuple(min(1.0, max(0.0, float(s[i]))) for i in SERVO_TO_MOTOR)  # type: ignore[return-value]


class MspFrames:
    """Counts complete MSP v1/v2 frames in a byte stream in one direction ('<' requests or '>'/'!' replies)."""

    def __init__(self, directions: bytes) -> None:
        self.directions = directions
        self.count = 0
        self._buf = bytearray()

    def feed(self, data: bytes) -> None:
        buf = self._buf
        buf += data
        while True:
            i = buf.find(b"$")
            if i < 0:
                buf.clear()
                return
            del buf[:i]
            if len(buf) < 3:
                return
            if buf[1:2] not in (b"M", b"X") or buf[2] not in self.directions:
                del buf[:1]
                continue
            if buf[1:2] == b"M":
                if len(buf) < 5:
                    return
                n = 6 + buf[3]
            else:
                if len(buf) < 8:
                    return
                n = 9 + (buf[6] | buf[7] << 8)
            if len(buf) < n:
                return
            del buf[:n]
            self.count += 1


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_tcp_pair() -> int:
    """A TCP port P with P+1 free too (UART1 and UART2), below the ephemeral range: a client that keeps
    connecting to a port in that range before anything listens can end up connected to itself."""
    import random

    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(200):
        p = rng.randrange(20000, 32000)
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", p))
                b.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue
    raise OSError("no two adjacent free TCP ports on 127.0.0.1 in 20000..32000")


def msp_v1(cmd: int, payload: bytes = b"") -> bytes:
    body = bytes([len(payload), cmd]) + payload
    crc = 0
    for b in body:
        crc ^= b
    return b"$M<" + body + bytes([crc])


@dataclass
class SitlOptions:
    binary: Path
    lockstep: bool = True  # the time shim's virtual clock; False: the SITL's own wall clock
    workdir: Path | None = None  # where eeprom.bin lives; a fresh temporary folder by default
    boot_s: float = 0.05  # virtual time the firmware boots for before the first state packet
    log: bool = False


class SitlProcess:
    """The SITL binary running in its own folder with its ports moved to free ones (through the shim)."""

    def __init__(self, options: SitlOptions, eeprom: bytes | None = None) -> None:
        self.options = options
        self._tmp = None
        if options.workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="flyhil-sitl-")
            self.workdir = Path(self._tmp.name)
        else:
            self.workdir = Path(options.workdir)
            self.workdir.mkdir(parents=True, exist_ok=True)
        if eeprom is not None:
            (self.workdir / "eeprom.bin").write_bytes(eeprom)
        self.pwm = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.pwm.bind(("127.0.0.1", 0))
        self.pwm.setblocking(False)
        self.state_port = _free_port(socket.SOCK_DGRAM)
        self.uart1_port = _free_tcp_pair()
        self.state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.page = TimePage() if options.lockstep else None
        shim = build_shim()
        env = dict(os.environ)
        env["FLYHIL_SITL_PORTS"] = f"{self.state_port},{self.pwm.getsockname()[1]},{self.uart1_port - 1}"
        if self.page is not None:
            env.update(self.page.env(shim))
            self.page.target_ns = 0
        else:
            pre = env.get("LD_PRELOAD")
            env["LD_PRELOAD"] = f"{shim}{':' + pre if pre else ''}"
        self.log_path = self.workdir / "sitl.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115
        self.proc = subprocess.Popen([str(options.binary)], cwd=self.workdir, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)  # fmt: skip

    def alive(self) -> bool:
        return self.proc.poll() is None

    def connect(self, port: int, timeout_s: float = 10.0, on_wait=None) -> socket.socket:
        deadline = time.monotonic() + timeout_s
        while True:
            if not self.alive():
                raise ChildProcessError(f"the SITL exited ({self.proc.returncode}); see {self.log_path}")
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=0.2)
                if s.getsockname() == s.getpeername():  # a self-connection, not the SITL
                    s.close()
                    raise ConnectionRefusedError
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                s.setblocking(False)
                return s
            except OSError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the SITL's TCP port {port} did not open; see {self.log_path}") from None
                if on_wait is not None:
                    on_wait()
                else:
                    time.sleep(0.02)

    def accepted(self, uart: int) -> bool:
        """Whether the SITL's log says it took a client on UARTn (serial_tcp's onAccept)."""
        self._log.flush()
        return f"[NEW]UART{uart}:".encode() in self.log_path.read_bytes()

    def eeprom(self) -> bytes | None:
        p = self.workdir / "eeprom.bin"
        return p.read_bytes() if p.exists() else None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()
        self.pwm.close()
        self.state.close()
        if self.page is not None:
            self.page.close()
        if self._tmp is not None:
            self._tmp.cleanup()


def _recv_all(sock: socket.socket) -> bytes:
    out = bytearray()
    while True:
        try:
            chunk = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            break
        if not chunk:
            raise ConnectionError("the SITL closed its MSP port")
        out += chunk
    return bytes(out)


# -- provisioning: the emulated FC's settings written into the SITL's eeprom through its own CLI --------------


def cli_lines(fc_config: FcConfig) -> list[str]:
    """The CLI commands that give the SITL the emulated FC's settings (the emulation's own `diff all`), with
    what the SITL target needs: its defaults differ (GPS, TELEMETRY), it has no DShot (isMotorProtocolDshot is
    false, so the mixer's low end is min_throttle: set to the DShot idle), and UART2 carries MSP for the
    harness's own queries; gyro and PID at the emulation's 2 kHz."""
    from harness.fc.board import Board
    from harness.fc.cli import Cli
    from harness.sim import SimConfig, Start

    sim = Sim(SimConfig())
    sim.reset(Start())
    text = Cli(Board(sim, fc_config).fc).run("diff all")
    lines = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#") or line.split()[0] in ("board_name", "manufacturer_id", "save"):
            continue
        lines.append(line)
    # The emulation runs gyro and PID at 2 kHz without the dynamic notch: 8 kHz fake gyro / 4, PID every sample.
    lines += ["feature -GPS", "feature -TELEMETRY", "feature -DYNAMIC_FILTER", "serial 1 1 115200 57600 0 115200",
              "set gyro_sync_denom = 4", "set pid_process_denom = 1"]  # fmt: skip
    if fc_config.motor_pwm_protocol.startswith("DSHOT"):
        lines.append(f"set min_throttle = {fc_config.min_command + round(fc_config.dshot_idle_value / 10)}")
    lines += [f"set max_throttle = {fc_config.max_throttle}", f"set min_command = {fc_config.min_command}"]
    return lines


def provision(binary: Path, fc_config: FcConfig, timeout_s: float = 30.0) -> bytes:
    """The SITL's eeprom.bin holding `fc_config`, made once per (binary, settings) and cached."""
    lines = cli_lines(fc_config)
    key = hashlib.sha256(binary.read_bytes() + "\n".join(lines).encode()).hexdigest()[:16]
    cached = cache_dir() / f"sitl-eeprom-{key}.bin"
    if cached.exists():
        return cached.read_bytes()
    proc = SitlProcess(SitlOptions(binary, lockstep=False))
    try:
        sock = proc.connect(proc.uart1_port, timeout_s)
        sock.setblocking(True)
        sock.settimeout(timeout_s)
        sock.sendall(b"#\r\n")
        _read_until(sock, b"# ", timeout_s)
        for line in lines:
            sock.sendall(line.encode() + b"\r\n")
            _read_until(sock, b"\r\n# ", timeout_s)
        sock.sendall(b"save\r\n")  # the SITL writes eeprom.bin and exits (systemReset)
        proc.proc.wait(timeout_s)
        sock.close()
        data = proc.eeprom()
        if data is None:
            raise ChildProcessError(f"the SITL wrote no eeprom.bin; see {proc.log_path}")
    finally:
        proc.close()
    cached.parent.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, cached)
    return data


def _read_until(sock: socket.socket, marker: bytes, timeout_s: float) -> bytes:
    out = bytearray()
    deadline = time.monotonic() + timeout_s
    while marker not in out:
        if time.monotonic() > deadline:
            raise TimeoutError(f"the SITL's CLI did not answer: {bytes(out[-200:])!r}")
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("the SITL closed its CLI")
        out += chunk
    return bytes(out)


# -- the board: the SITL on the sim, one 2 kHz step at a time -----------------------------------------------


class _SitlFc:
    """What the world needs of the FC: its UART (`port`, set by the World) and whether it is armed."""

    def __init__(self, board: SitlBoard) -> None:
        self._board = board
        self.port: SerialPort | None = None

    @property
    def armed(self) -> bool:
        return self._board.armed()

    @property
    def time_us(self) -> int:
        return round(self._board.time_s * 1e6)


class SitlBoard:
    """The Board's interface (step, time_s, fc.port) with Betaflight's SITL as the FC.

    Lockstep (the default): each step sends the state at t, hands over the UART bytes that have arrived by t,
    lets the firmware run to t + 0.5 ms on the shim's clock, takes the PWM it sent and any MSP bytes it wrote
    (waiting, while a reply is due, until its TCP thread has flushed them), and steps the sim with that PWM.
    Without lockstep the firmware runs on the wall clock and each step takes whatever it has sent by then."""

    dt_s = PID_LOOP_US * 1e-6

    def __init__(self, sim: Sim, fc_config: FcConfig | None = None, imu_config=None,
                 port: SerialPort | None = None, *, binary: str | os.PathLike | None = None, lockstep: bool = True,
                 hold_steps: int = 8) -> None:  # fmt: skip
        if abs(sim.config.dt_s - self.dt_s) > 1e-12:
            raise ValueError(f"the SITL backend steps at 2 kHz: the sim's dt_s must be 0.0005, not {sim.config.dt_s}")
        self.sim = sim
        self.fc_config = fc_config or FcConfig()
        self.binary = sitl_path(binary)
        self.lockstep = lockstep
        self.hold_steps = hold_steps
        eeprom = provision(self.binary, self.fc_config)
        self.process = SitlProcess(SitlOptions(self.binary, lockstep=lockstep), eeprom)
        self.fc = _SitlFc(self)
        self.fc.port = port
        self.motors = (0.0, 0.0, 0.0, 0.0)
        self.servo_packets = 0
        self._k = 0
        self._sent_udp = 0
        self._sent_tcp = 0
        self._requests = MspFrames(b"<")
        self._replies = MspFrames(b">!")
        self._quiet = hold_steps  # steps since the last UART byte either way
        self._aux_out = bytearray()
        self._aux_replies = MspFrames(b">!")
        page = self.process.page
        try:
            if page is not None:
                options_boot_s = 0.05
                page.target_ns = 0

                def advance() -> None:  # boot on the virtual clock while the TCP port opens
                    parks = page["parks"]
                    page.target_ns = page.target_ns + 1_000_000
                    page.wait("parks", parks + 1, alive=self.process.alive)

                # No select cap while the firmware boots: dyad's stream list is not thread-safe, and a TCP thread
                # that loops every 200 us while the main thread opens the UARTs' listeners can lose one of them.
                cap = page["select_cap_us"]
                page.set("select_cap_us", 0)
                page.wait("attached", 1, alive=self.process.alive)
                page.wait("parks", 1, alive=self.process.alive)  # the first sleep parks at 0
                self.msp = self.process.connect(self.process.uart1_port, on_wait=advance)
                self.aux = self.process.connect(self.process.uart1_port + 1, on_wait=advance)
                dt_ns = round(self.dt_s * 1e9)
                boot = (max(page.target_ns, round(options_boot_s * 1e9)) // dt_ns + 1) * dt_ns
                for uart in (1, 2):
                    deadline = time.monotonic() + 5.0
                    while not self.process.accepted(uart):
                        if time.monotonic() > deadline:
                            raise TimeoutError(f"the SITL did not take the harness's client on UART{uart}")
                        time.sleep(0.01)
                page.set("select_cap_us", cap)
                parks = page["parks"]
                page.target_ns = boot
                page.wait("parks", parks + 1, alive=self.process.alive)
                self._t0_ns = page.now_ns
            else:
                self.msp = self.process.connect(self.process.uart1_port)
                self.aux = self.process.connect(self.process.uart1_port + 1)
                self._t0_wall = time.monotonic()
        except BaseException:
            self.process.close()
            raise

    @property
    def time_s(self) -> float:
        return self._k * self.dt_s

    def _fw_time_s(self) -> float:
        return (self._t0_ns * 1e-9 if self.lockstep else 1.0) + self._k * self.dt_s

    def step(self) -> None:
        proc, page = self.process, self.process.page
        proc.state.sendto(fdm_packet(self.sim, self._fw_time_s()), ("127.0.0.1", proc.state_port))
        self._sent_udp += 1
        incoming = self.fc.port.poll() if self.fc.port is not None else b""
        aux = bytes(self._aux_out)
        self._aux_out.clear()
        if incoming:
            self.msp.sendall(incoming)
            self._requests.feed(incoming)
        if aux:
            self.aux.sendall(aux)
        self._sent_tcp += len(incoming) + len(aux)
        if incoming or aux:
            self._quiet = 0
        if page is not None:
            alive = proc.alive
            page.wait("udp_done", self._sent_udp, alive=alive)
            page.wait("tcp_done", self._sent_tcp, alive=alive)
            parks = page["parks"]
            page.target_ns = self._t0_ns + (self._k + 1) * round(self.dt_s * 1e9)
            page.wait("parks", parks + 1, alive=alive)
            due = self._requests.count > self._replies.count or self._quiet < self.hold_steps
            if due or self._aux_replies.count < self._aux_expected:
                page.wait("tcp_selects", page["tcp_selects"] + 2, alive=alive)
        out = _recv_all(self.msp)
        if out:
            self._replies.feed(out)
            self._quiet = 0
            if self.fc.port is not None:
                self.fc.port.write(out)
        else:
            self._quiet += 1
        got = _recv_all(self.aux)
        if got:
            self._aux_in += got
            self._aux_replies.feed(got)
        while True:
            try:
                data = proc.pwm.recv(64)
            except (BlockingIOError, InterruptedError):
                break
            if len(data) == SERVO.size:
                self.motors = motors_from_servo(data)
                self.servo_packets += 1
        self.sim.step(self.motors)
        self._k += 1

    _aux_expected = 0
    _aux_in = b""

    def query(self, cmd: int, payload: bytes = b"", max_steps: int = 200) -> bytes:
        """One MSP v1 request on the harness's own port (UART2), stepping the world until the reply arrives
        (in lockstep this moves the flight on by those steps). Returns the reply's payload."""
        self._aux_in = b""
        self._aux_expected = self._aux_replies.count + 1
        self._aux_out += msp_v1(cmd, payload)
        for _ in range(max_steps):
            self.step()
            if self._aux_replies.count >= self._aux_expected:
                break
        else:
            raise TimeoutError(f"the SITL did not answer MSP {cmd} on UART2")
        data = self._aux_in
        i = data.find(b"$M")
        n = data[i + 3]
        return data[i + 5 : i + 5 + n]

    _closed_armed: bool | None = None

    def armed(self) -> bool:
        if self._closed_armed is not None:
            return self._closed_armed
        status = self.query(101)  # MSP_STATUS: flight mode flags at offset 6, bit 0 = ARM box active
        return bool(struct.unpack_from("<I", status, 6)[0] & 1)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt_s)):
            self.step()

    def run_realtime(self, batch_s: float = 0.01) -> None:
        steps = round(batch_s / self.dt_s)
        start, done = time.monotonic(), 0
        while True:
            for _ in range(steps):
                self.step()
            done += steps
            delay = start + done * self.dt_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def close(self) -> None:
        if self._closed_armed is None and self.process.alive():
            try:
                self._closed_armed = self.armed()  # kept: the world asks after the flight (evaluate's disarmed)
            except (OSError, TimeoutError, ChildProcessError):
                self._closed_armed = False
        for s in (getattr(self, "msp", None), getattr(self, "aux", None)):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self.process.close()


def sitl_factory(binary: str | os.PathLike | None = None, lockstep: bool = True):
    """A World board factory: World(..., board=sitl_factory(path))."""
    path = sitl_path(binary)

    def make(sim: Sim, fc_config: FcConfig | None = None, imu_config=None) -> SitlBoard:
        return SitlBoard(sim, fc_config, imu_config, binary=path, lockstep=lockstep)

    return make


__all__ = ["BUILD_HINT", "SitlBoard", "SitlProcess", "cli_lines", "fdm_packet", "provision", "sitl_factory",
           "sitl_path"]  # fmt: skip
