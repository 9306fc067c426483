"""`flyhil mocap`: stream motion capture of a simulated hover over UDP as MAVLink, in real time.

The drone hovers open loop at its trimmed command; open-loop hover drifts, so when it has wandered more than
0.3 m or tilted more than 15 degrees it is put back at the start (the stream's clock runs on). Stops after
--seconds, or at Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import socket
import time

from harness.mocap import MocapConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mocap", help="stream mocap of a simulated hover as MAVLink over UDP", description=__doc__)
    p.add_argument("--udp", required=True, metavar="HOST:PORT", help="where to send, e.g. 127.0.0.1:14550")
    p.add_argument("--rate-hz", type=float, default=MocapConfig.rate_hz, help="capture rate (default 120)")
    p.add_argument("--latency-ms", type=float, default=MocapConfig.latency_s * 1000, help="default 5")
    p.add_argument("--dropout", type=float, default=0.0, help="probability a body drops out of a frame")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--marker", type=float, nargs=3, default=(1.0, 0.5, 0.0), metavar=("X", "Y", "Z"),
                   help="goal marker position, cage frame, m (default 1.0 0.5 0.0)")  # fmt: skip
    p.add_argument("--seconds", type=float, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--system-id", type=int, default=MocapConfig.system_id, help="MAVLink system id (default 255)")
    p.add_argument("--component-id", type=int, default=MocapConfig.component_id,
                   help="MAVLink component id (default 197, MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)")  # fmt: skip
    p.set_defaults(func=run)


def parse_udp(text: str) -> tuple[str, int]:
    """HOST:PORT with the host resolved to an IPv4 address, as the sender needs it (checked before streaming)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--udp {text!r} must be HOST:PORT with a port 1..65535")
    try:
        address = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
    except (socket.gaierror, UnicodeError) as e:
        raise ValueError(f"--udp {text!r}: cannot resolve host {host!r} ({e})") from e
    return address, int(port)


def run(args: argparse.Namespace) -> int:
    from harness.mocap import MocapStream, UdpSender
    from harness.sim import Sim, Start, trim_hover_command

    host, port = parse_udp(args.udp)
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ValueError(f"--seconds {args.seconds!r} must be positive")
    if not math.isfinite(args.latency_ms):
        raise ValueError(f"--latency-ms {args.latency_ms!r} must be finite")
    config = MocapConfig(rate_hz=args.rate_hz, latency_s=args.latency_ms / 1000, dropout_prob=args.dropout,
                         system_id=args.system_id, component_id=args.component_id, seed=args.seed)  # fmt: skip
    if not all(math.isfinite(v) for v in args.marker):
        raise ValueError(f"--marker {args.marker} must be finite")
    sender = UdpSender(host, port)
    stream = MocapStream(sender, config)
    stream.set_marker(tuple(args.marker))
    sim = Sim()
    cmd = trim_hover_command(sim)
    start = Start(position_m=(0.0, 0.0, 1.0), rotor_speed_rad_s=sim.hover_rotor_speed())
    sim.reset(start)
    u = (cmd, cmd, cmd, cmd)
    episode_t0 = 0.0  # stream time at the current episode's start
    resets = 0
    s = sim.state()
    print(f"flyhil mocap: ATT_POS_MOCAP + LANDING_TARGET at {config.rate_hz:g} Hz and HEARTBEAT at 1 Hz from "
          f"{config.system_id}/{config.component_id} to {host}:{port} (Ctrl-C stops)")  # fmt: skip
    wall0 = time.monotonic()
    try:
        while args.seconds is None or time.monotonic() - wall0 < args.seconds:
            wall = time.monotonic() - wall0
            while episode_t0 + sim.time_s < wall:
                sim.step(u)
                s = sim.state()
                stream.update(s._replace(t_s=episode_t0 + s.t_s))
            tilt = math.acos(max(-1.0, min(1.0, math.cos(s.rpy_rad[0]) * math.cos(s.rpy_rad[1]))))
            if math.dist(s.position_m, start.position_m) > 0.3 or tilt > math.radians(15):
                episode_t0 += sim.time_s
                sim.reset(start)
                resets += 1
            time.sleep(0.5 / config.rate_hz)
    except KeyboardInterrupt:
        pass
    except OSError as e:  # the first frame goes out at once, so this is the first thing that happens
        raise ValueError(f"--udp {args.udp!r}: cannot send there ({e})") from e
    finally:
        sender.close()
    print(f"sent {stream.frames_sent} frames in {time.monotonic() - wall0:.1f} s ({resets} hover restarts)")
    return 0
