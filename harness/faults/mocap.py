"""Motion-capture faults, between the tracker and its UDP relay: dropouts, frozen poses, latency, jumps, and
timestamp jitter.

`MocapFaults.install` hooks one `MocapStream` at its two seams, leaving the stream's own capture and noise
untouched: the frame on its way to the encoder (a frozen drone pose with fresh timestamps, a jump: the drone
reported `severity` metres off along `heading_deg` in the cage frame, as when the tracker swaps markers;
jitter: each capture time off by N(0, severity) s, so a late frame can arrive older than its predecessor
and the receiver drops it) and the datagram on its way to the socket (dropout: lost with probability
`severity`; latency: held back `severity` s). Held datagrams go out on the 1 kHz sensor tick they fall due.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace

from harness.faults.base import FlightClock, seeded
from harness.faults.spec import FaultSpec
from harness.mocap.stream import MocapFrame, MocapStream

KINDS = {"mocap_dropout", "mocap_freeze", "mocap_latency", "mocap_jump", "mocap_jitter"}


class MocapFaults:
    def __init__(self, clock: FlightClock, specs: Sequence[FaultSpec], seed: int) -> None:
        self._clock = clock
        self._faults = seeded(specs, seed, KINDS)
        self._held: deque[tuple[float, bytes]] = deque()
        self._last_drone = None

    def install(self, stream: MocapStream) -> None:
        encode, send, update = stream.encode, stream._send, stream.update
        self._send = send

        def faulty_encode(frame: MocapFrame) -> bytes:
            return encode(self._frame(frame))

        def faulty_send(data: bytes) -> None:
            self._datagram(data)

        def faulty_update(state):
            self._release()
            return update(state)

        # The stream calls these through its own attributes; instance attributes take their place.
        stream.encode, stream._send, stream.update = faulty_encode, faulty_send, faulty_update

    def _frame(self, frame: MocapFrame) -> MocapFrame:
        t = self._clock()
        drone, t_s = frame.drone, frame.t_s
        for f in self._faults:
            if not f.active(t):
                continue
            kind = f.spec.kind
            if kind == "mocap_freeze" and self._last_drone is not None:
                drone = self._last_drone
            elif kind == "mocap_jump" and drone is not None:
                h = math.radians(f.spec.param("heading_deg"))
                (n, e, d), q = drone
                # Cage x is NED east, cage y NED north.
                drone = ((n + f.spec.severity * math.sin(h), e + f.spec.severity * math.cos(h), d), q)
            elif kind == "mocap_jitter":
                t_s = max(0.0, t_s + float(f.rng.normal(0.0, f.spec.severity)))
        if drone is not None and not any(f.active(t) and f.spec.kind == "mocap_freeze" for f in self._faults):
            self._last_drone = drone
        if drone is frame.drone and t_s == frame.t_s:
            return frame
        return replace(frame, t_s=t_s, drone=drone)

    def _datagram(self, data: bytes) -> None:
        t = self._clock()
        delay = 0.0
        for f in self._faults:
            if not f.active(t):
                continue
            if f.spec.kind == "mocap_dropout" and f.rng.random() < f.spec.severity:
                return
            if f.spec.kind == "mocap_latency":
                delay += f.spec.severity
        if delay > 0 or self._held:
            self._held.append((self._clock.world_s + delay, data))
            self._release()
        else:
            self._send(data)

    def _release(self) -> None:
        held = self._held
        if not held:
            return
        now = self._clock.world_s
        # Datagrams held for different delays fall due out of order: send each as it does.
        due = [d for t, d in held if t <= now]
        if due:
            rest = [(t, d) for t, d in held if t > now]
            held.clear()
            held.extend(rest)
            for d in due:
                self._send(d)
