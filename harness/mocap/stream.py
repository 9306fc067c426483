"""OptiTrack-like motion capture of the drone and the goal marker, relayed as MAVLink over UDP.

Capture. Frames at `rate_hz` (120 Hz, the paper's OptiTrack) on the simulation clock: frame k is captured
at k / rate_hz from the latest state at or after that time. Each rigid body's pose gets white noise:
position N(0, position_noise_m) per axis, attitude a rotation by a random vector with N(0, angle_noise_rad)
per axis. Each body can drop out of a frame with probability `dropout_prob` (occluded markers), and a frame
is sent `latency_s` after its capture (Motive's processing plus the WiFi relay). All noise comes from
`seed`: the same seed and states give the same bytes.

Frames on the wire (MAVLink 2, common dialect, laid out by pymavlink's message definitions):
- The drone: ATT_POS_MOCAP (#138), as PX4's and ArduPilot's external-vision input expects it: position x, y,
  z in a local NED frame (north, east, down) in metres, and q = (w, x, y, z) the rotation from the FRD body
  (forward, right, down) to that NED frame. From the cage frame (ENU: x east, y north, z up; FLU body):
      north = y_cage, east = x_cage, down = -z_cage;  q_ned = q(ENU->NED) * q_cage * q(FLU->FRD),
  both fixed rotations being 180 degrees turns: about (1, 1, 0)/sqrt 2 and about body x. Yaw in NED is
  then 90 deg - cage yaw (0 = facing north), roll is the same and pitch flips sign. This yaw is LiDARVel's
  "simulated compass". covariance[0] = NaN: unknown, as the message defines.
- The goal marker: LANDING_TARGET (#149) with its MAVLink 2 pose fields: frame MAV_FRAME_LOCAL_NED, x, y, z
  and q as above (the marker's own axes taken as FLU), position_valid 1, type LANDING_TARGET_TYPE_VISION_OTHER,
  target_num 1, distance = the drone-to-marker distance; the camera-angle fields are 0 (no camera).
time_usec of both is the capture time in microseconds of simulation time.

The link, as a MAVLink peer: one sequence number per link (system_id, component_id), advancing by one with every
packet of every type, so a receiver's loss counter (pymavlink's mav_loss, MAVProxy's link status) sees no
gaps. A HEARTBEAT goes out once a second of the stream's clock (at 0 s, 1 s, ...), in the first datagram due
at or after that time: type MAV_TYPE_ONBOARD_CONTROLLER and autopilot MAV_AUTOPILOT_INVALID (a MAVLink
component that is not a flight controller, so ground stations do not take it for the vehicle), state ACTIVE.
"""

from __future__ import annotations

import math
import socket
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from learner.onboard.frames import cage_to_ned, quat_mul

if TYPE_CHECKING:
    from harness.sim import Pose, SimState

Quaternion = tuple[float, float, float, float]
Vector = tuple[float, float, float]
HEARTBEAT_PERIOD_S = 1.0  # MAVLink's 1 Hz


@dataclass(frozen=True)
class MocapConfig:
    """[mocap]: capture rate, noise, latency, dropouts and the MAVLink identity of the relay."""

    rate_hz: float = 120.0
    position_noise_m: float = 0.0003
    angle_noise_rad: float = 0.0017  # 0.1 degree
    latency_s: float = 0.005
    dropout_prob: float = 0.0
    system_id: int = 255
    component_id: int = mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # no mocap id exists; this is the closest
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"mocap rate_hz={self.rate_hz!r} must be between 1 and 1000")
        for name in ("position_noise_m", "angle_noise_rad", "latency_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"mocap {name}={value!r} must be finite and >= 0")
        if not 0.0 <= self.dropout_prob < 1.0:
            raise ValueError(f"mocap dropout_prob={self.dropout_prob!r} must be in [0, 1)")
        for name in ("system_id", "component_id"):  # 0 addresses every system (component): no sender's id
            value = getattr(self, name)
            if not (isinstance(value, int) and 1 <= value <= 255):
                raise ValueError(f"mocap {name}={value!r} must be an integer 1..255")


def _rotvec_quat(v: np.ndarray) -> Quaternion:
    angle = math.sqrt(v.dot(v))  # np.linalg.norm's own sum, without its checks (it runs 240 times a second)
    if angle < 1e-15:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(angle / 2) / angle
    x, y, z = v.tolist()
    return (math.cos(angle / 2), x * s, y * s, z * s)


_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, length, incompat and compat flags, seq, system, component, id


class _Packer:
    """One message type's unsigned MAVLink 2 packets, byte for byte as pymavlink's encode and pack make them
    (the message class's own struct and CRC extra; the payload's trailing zeros cut, one byte kept), without a
    message object per packet: the stream sends 240 a second."""

    def __init__(self, message: type, system_id: int, component_id: int) -> None:
        self._payload = message.unpacker.pack
        self._id_low, self._id_high = message.id & 0xFFFF, message.id >> 16
        self._crc_extra = bytes((message.crc_extra,))
        self._source = system_id, component_id

    def __call__(self, seq: int, *fields) -> bytes:
        payload = self._payload(*fields).rstrip(b"\0") or b"\0"
        header = _V2_HEADER.pack(253, len(payload), 0, 0, seq, *self._source, self._id_low, self._id_high)
        crc = mavlink.x25crc(header[1:] + payload + self._crc_extra).crc
        return header + payload + crc.to_bytes(2, "little")


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """One capture: NED poses of the drone and marker (None where the body dropped out)."""

    t_s: float
    drone: tuple[Vector, Quaternion] | None
    marker: tuple[Vector, Quaternion] | None


class MocapStream:
    """Samples poses from simulation states and hands each frame's MAVLink bytes to `send` when due."""

    def __init__(self, send: Callable[[bytes], None], config: MocapConfig | None = None) -> None:
        self.config = config or MocapConfig()
        self._send = send
        self._rng = np.random.default_rng(self.config.seed)
        self._mav = mavlink.MAVLink(None, srcSystem=self.config.system_id, srcComponent=self.config.component_id)
        ids = self.config.system_id, self.config.component_id
        self._mocap_packet = _Packer(mavlink.MAVLink_att_pos_mocap_message, *ids)
        self._target_packet = _Packer(mavlink.MAVLink_landing_target_message, *ids)
        self._next_frame = 0
        self._queue: deque[tuple[float, MocapFrame]] = deque()
        self._marker: tuple[Vector, Quaternion] = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        self._next_heartbeat_s = 0.0
        self._heartbeat = b""  # one due, to go out with the next datagram
        self.frames_sent = 0
        self.heartbeats_sent = 0

    def set_marker(self, position_m: Vector, quaternion: Quaternion = (1.0, 0.0, 0.0, 0.0)) -> None:
        """The goal marker's pose in the cage frame."""
        self._marker = (tuple(position_m), tuple(quaternion))

    def due(self, t_s: float) -> bool:
        """Whether update() at time t_s would capture or send a frame."""
        return self._next_frame / self.config.rate_hz <= t_s or (bool(self._queue) and self._queue[0][0] <= t_s)

    def update(self, state: SimState | Pose) -> list[MocapFrame]:
        """Capture every frame due by state.t_s from this state, send every frame whose latency has passed.

        Returns the frames sent now (what went on the wire, for logging and tests)."""
        cfg = self.config
        while self._next_frame / cfg.rate_hz <= state.t_s:
            t_capture = self._next_frame / cfg.rate_hz
            self._next_frame += 1
            frame = MocapFrame(
                t_capture,
                self._capture(state.position_m, state.quaternion),
                self._capture(*self._marker),
            )
            self._queue.append((t_capture + cfg.latency_s, frame))
        if self._next_heartbeat_s <= state.t_s and not self._heartbeat:
            self._heartbeat = self._pack(
                self._mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                )
            )
            self._next_heartbeat_s = (math.floor(state.t_s / HEARTBEAT_PERIOD_S) + 1) * HEARTBEAT_PERIOD_S
        sent = []
        while self._queue and self._queue[0][0] <= state.t_s:
            frame = self._queue.popleft()[1]
            self._send(self._take_heartbeat() + self.encode(frame))
            self.frames_sent += 1
            sent.append(frame)
        return sent

    def _take_heartbeat(self) -> bytes:
        data, self._heartbeat = self._heartbeat, b""
        self.heartbeats_sent += bool(data)
        return data

    def _pack(self, msg) -> bytes:
        """A packet with this link's next sequence number (pymavlink's pack leaves counting to send())."""
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return data

    def _capture(self, position_m: Vector, quaternion: Quaternion) -> tuple[Vector, Quaternion] | None:
        cfg = self.config
        # Draw every number whether or not the body drops out, so a dropout never shifts later noise.
        dp = self._rng.normal(0.0, cfg.position_noise_m, 3)
        rotvec = self._rng.normal(0.0, cfg.angle_noise_rad, 3)
        dropped = self._rng.random() < cfg.dropout_prob
        if dropped:
            return None
        noisy_q = quat_mul(_rotvec_quat(rotvec), quaternion)  # a small rotation in the cage frame
        (x, y, z), (dx, dy, dz) = position_m, dp.tolist()
        return cage_to_ned((x + dx, y + dy, z + dz), noisy_q)

    def encode(self, frame: MocapFrame) -> bytes:
        """The MAVLink 2 packets of one frame, drone first."""
        t_us = round(frame.t_s * 1e6)
        out = b""
        mav = self._mav
        if frame.drone is not None:
            (n, e, d), q = frame.drone
            # att_pos_mocap_encode(t_us, q, n, e, d, covariance) in the message's wire order
            out += self._mocap_packet(mav.seq, t_us, *q, n, e, d, math.nan, *_ZEROS20)
            mav.seq = (mav.seq + 1) % 256
        if frame.marker is not None:
            (n, e, d), q = frame.marker
            dist = math.dist(frame.drone[0], (n, e, d)) if frame.drone is not None else 0.0
            # landing_target_encode(t_us, target_num 1, MAV_FRAME_LOCAL_NED, angle_x, angle_y, dist, size_x,
            # size_y, n, e, d, q, LANDING_TARGET_TYPE_VISION_OTHER, position_valid 1) in wire order
            out += self._target_packet(mav.seq, t_us, 0.0, 0.0, dist, 0.0, 0.0, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                       n, e, d, *q, mavlink.LANDING_TARGET_TYPE_VISION_OTHER, 1)  # fmt: skip
            mav.seq = (mav.seq + 1) % 256
        return out


_ZEROS20 = (0.0,) * 20


class UdpSender:
    """Sends each frame's bytes as one UDP datagram to (host, port)."""

    def __init__(self, host: str, port: int) -> None:
        self._addr = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def __call__(self, data: bytes) -> None:
        if data:
            self._sock.sendto(data, self._addr)

    def close(self) -> None:
        self._sock.close()
