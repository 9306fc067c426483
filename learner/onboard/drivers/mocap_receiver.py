"""The onboard motion-capture receiver: MAVLink over UDP, parsed by pymavlink, turned back into the cage frame.

The relay sends the drone as ATT_POS_MOCAP and the goal marker as LANDING_TARGET, both in a local NED frame
with FRD body axes (what PX4 and ArduPilot expect). The onboard code works in the cage frame (ENU, FLU
body), so each pose is converted back here: x = east, y = north, z = -down, and the quaternion through the
two fixed half-turns. Packets that arrive out of order (older time_usec than the newest seen) are counted
and dropped; a stream that stops shows up as samples growing old, which the loop flags as stale.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from learner.onboard.frames import ned_to_cage

Quaternion = tuple[float, float, float, float]


@dataclass
class MocapSample:
    t_s: float  # capture time, seconds (time_usec / 1e6)
    position_m: tuple[float, float, float]
    quaternion: Quaternion


@dataclass
class MocapReceiver:
    """Binds a UDP port and drains it without blocking: `poll()` returns the new drone and marker samples."""

    host: str = "127.0.0.1"
    port: int = 14550
    out_of_order: int = 0
    bad_packets: int = 0
    _sock: socket.socket = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.host, self.port))
        self._sock.setblocking(False)
        self.port = self._sock.getsockname()[1]  # port 0 asks the OS for a free one
        self._mav = mavlink.MAVLink(None)
        self._newest_us = {mavlink.MAVLINK_MSG_ID_ATT_POS_MOCAP: -1, mavlink.MAVLINK_MSG_ID_LANDING_TARGET: -1}

    def poll(self) -> tuple[list[MocapSample], list[MocapSample]]:
        drone, marker = [], []
        while True:
            try:
                data = self._sock.recv(2048)
            except BlockingIOError:
                return drone, marker
            try:
                messages = self._mav.parse_buffer(data) or []
            except mavlink.MAVError:
                self.bad_packets += 1
                continue
            for m in messages:
                msg_id = m.get_msgId()
                if msg_id not in self._newest_us:
                    continue
                if m.time_usec <= self._newest_us[msg_id]:
                    self.out_of_order += 1
                    continue
                self._newest_us[msg_id] = m.time_usec
                position, q = ned_to_cage((m.x, m.y, m.z), tuple(m.q))
                (drone if msg_id == mavlink.MAVLINK_MSG_ID_ATT_POS_MOCAP else marker).append(
                    MocapSample(m.time_usec * 1e-6, position, q)
                )

    def close(self) -> None:
        self._sock.close()
