"""`flyhil fc`: the emulated Betaflight 3.5 FC on the simulated drone in its cage, in real time, MSP on a pty or TCP."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fc", help="run the emulated flight controller with MSP on a pty or TCP", description=__doc__)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve MSP on a new pseudo-terminal (open it with pyserial)")
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve MSP on 127.0.0.1:PORT (Betaflight SITL: 5761)")
    p.add_argument("--fc-config", metavar="TOML", help="a file with [fc] and/or [imu] tables")
    p.add_argument("--seed", type=int, help="IMU noise and bias seed (overrides [imu] seed)")
    p.add_argument("--eeprom", metavar="FILE", help="the FC's saved settings (JSON), as SITL keeps eeprom.bin: "
                   "loaded at boot when it exists, written by MSP_EEPROM_WRITE and the CLI's save")  # fmt: skip
    p.add_argument("--backend", choices=("emulated", "sitl"), default="emulated",
                   help="the emulated FC, or Betaflight 3.5.7's SITL build in lockstep with the sim, paced to the "
                   "wall clock (docs/sitl.md)")  # fmt: skip
    p.add_argument("--sitl", metavar="PATH", help="the Betaflight 3.5.7 SITL binary (default: $FLYHIL_SITL)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    if args.tcp is not None and not 0 <= args.tcp <= 65535:
        print(f"flyhil fc: --tcp {args.tcp}: a TCP port is 0..65535", file=sys.stderr)
        return 2
    try:
        return _run(args)
    except (OSError, ValueError) as e:
        print(f"flyhil fc: {e}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    import os

    from harness.fc.board import Board
    from harness.fc.config import FcConfig
    from harness.fc.settings import Eeprom
    from harness.fc.transport import PtyPort, TcpPort
    from harness.imu.icm20602 import Icm20602Config
    from harness.sim import Sim, SimConfig, Start
    from learner.config import from_toml

    fc_config, imu_config = FcConfig(), Icm20602Config()
    if args.fc_config:
        import tomllib

        with open(args.fc_config, "rb") as fh:
            tables = tomllib.load(fh)
        if "fc" in tables:
            fc_config = from_toml(FcConfig, args.fc_config, "fc")
        if "imu" in tables:
            imu_config = from_toml(Icm20602Config, args.fc_config, "imu")
    if args.seed is not None:
        imu_config = Icm20602Config(**{**imu_config.__dict__, "seed": args.seed})
    eeprom = Eeprom(args.eeprom)
    eeprom.load()  # a bad file fails here, before the port opens
    if args.pty:
        port = PtyPort()
    else:
        try:
            port = TcpPort(args.tcp)
        except OSError as e:
            raise OSError(f"cannot listen on 127.0.0.1:{args.tcp}: {os.strerror(e.errno) if e.errno else e}") from None
    sim = Sim(SimConfig(dt_s=0.0005))
    sim.reset(Start())
    try:
        if args.backend == "sitl":
            from harness.fc_sitl.backend import SitlBoard

            board = SitlBoard(sim, fc_config, imu_config, port, binary=args.sitl)
        else:
            board = Board(sim, fc_config, imu_config, port, eeprom=eeprom)
    except ValueError:
        port.close()
        raise
    if args.pty:
        print(f"flyhil fc: MSP on {port.path} ({fc_config.baudrate} baud nominal); Ctrl-C to stop", flush=True)
    else:
        host, tcp_port = port.address
        print(f"flyhil fc: MSP on tcp://{host}:{tcp_port}; Ctrl-C to stop", flush=True)
    try:
        board.run_realtime()
    except KeyboardInterrupt:
        print("flyhil fc: stopped", flush=True)
    finally:
        port.close()
        if hasattr(board, "close"):
            board.close()
    return 0
