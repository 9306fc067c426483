"""The onboard program, as it starts on the drone's Raspberry Pi:

    python -m learner.onboard --devices learner/configs/drone.toml --controller pid --seconds 30 --goal 0 0 0

It opens the devices the config names, boots the FC link (and the ToF ring when the configuration uses it),
arms, flies the controller towards the goal marker in wall-clock time, lands under PID, disarms, and prints
one JSON line summarising the flight. The harness's real-time mode (`flyhil fly --realtime`) starts exactly
this program in a separate process, with a device config that points at its pty and UDP port.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from learner.config import from_toml
from learner.onboard.clock import WallClock
from learner.onboard.control import ControlLimits
from learner.onboard.devices import layout_path, load_device_config, open_devices
from learner.onboard.loop import HOVER_HEIGHT_M, FlightError, LoopConfig, OnboardLoop
from learner.onboard.slot import TRIM_SOURCES, TrimConfig, make_controller
from learner.onboard.streams import CONFIGS
from learner.onboard.tof_layout import read_layout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="learner.onboard", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--devices", required=True, help="device config (TOML)")
    ap.add_argument("--controller", default="pid", help="'pid' or a learnt controller's checkpoint")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--goal", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                    help="the goal marker; the drone hovers 1 m above it")  # fmt: skip
    ap.add_argument("--yaw", choices=("off", "on"), default="off")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trim", choices=TRIM_SOURCES, help="a learnt controller's goal trim source (default: auto)")
    ap.add_argument("--trim-config", type=Path, metavar="TOML",
                    help="a file whose [trim] table sets the goal trim, as [trim.room]: the cage")  # fmt: skip
    args = ap.parse_args(argv)
    trim = from_toml(TrimConfig, args.trim_config, "trim") if args.trim_config else TrimConfig()
    loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=args.yaw == "on"),
                             trim=replace(trim, source=args.trim or trim.source))  # fmt: skip
    device_config = load_device_config(args.devices)
    layout = read_layout(layout_path(device_config.tof.layout)) if loop_config.uses_tof else None
    controller = make_controller(args.controller, loop_config.limits, args.seed, loop_config.trim, layout)
    devices = open_devices(device_config, tof=loop_config.uses_tof)
    loop = OnboardLoop(devices, WallClock(), loop_config, controller)
    goal = np.array([*args.goal[:2], args.goal[2] + HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
    try:
        identity, records = loop.mission(args.seconds, goal)
    except FlightError as e:
        print(json.dumps({"ok": False, "error": str(e)}), flush=True)
        return 1
    finally:
        devices.mocap.close()
    heights = [float(r.position[2]) for r in records]
    print(json.dumps({
        "ok": True,
        "fc": identity,
        "steps": len(records),
        "final_position_m": [float(v) for v in records[-1].position],
        "heights_m": heights,
        "stale_steps": sum(bool(r.stale) for r in records),
    }), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
