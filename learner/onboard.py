"""The onboard program, as it starts on the drone's Raspberry Pi:

    python -m learner.onboard --devices learner/configs/drone.toml --controller pid --seconds 30 --goal 0 0 0

It opens the devices the config names, boots the FC link (and the ToF ring when the configuration uses it),
arms, flies the controller towards the goal marker in wall-clock time, lands under PID, disarms, and prints
one JSON line summarising the flight. The harness's real-time mode (`flyhil fly --realtime`) starts exactly
this program in a separate process, with a device config that points at its pty and UDP port.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

import numpy as np

from learner.clock import WallClock
from learner.control import ControlLimits
from learner.controller import TRIM_SOURCES, TrimConfig
from learner.devices import load_device_config, open_devices
from learner.loop import FlightError, LoopConfig, OnboardLoop
from learner.pid import ExplorationConfig, PidController
from learner.streams import CONFIGS

HOVER_HEIGHT_M = 1.0  # the goal is this far above the marker (the scenarios' hover_height_m)


def make_controller(spec: str, buffers: dict, limits: ControlLimits, seed: int, trim: TrimConfig | None = None):
    """The controller for the loop's slot (learner.controller.Controller), from its spec:
    'pid' (fly to the goal), 'explore' (the PID chasing random targets), 'package.module:Class' (any class
    with the Controller methods, built without arguments) or the path of a learnt controller's checkpoint.
    The PID reads the loop's stream `buffers`; every other controller sees only what the loop hands it.
    `trim`: a learnt controller's goal trim (learner.controller.TrimConfig; by default its defaults)."""
    if spec in ("pid", "explore"):
        exploration = ExplorationConfig() if spec == "explore" else None
        return PidController(buffers, limits=limits, explore=exploration, seed=seed)
    if ":" in spec and not Path(spec).exists():
        module, _, name = spec.partition(":")
        return getattr(importlib.import_module(module), name)()
    from learner.controller import load_controller

    return load_controller(spec, seed=seed, trim=trim)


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
    ap.add_argument("--trim", choices=TRIM_SOURCES, default="auto", help="a learnt controller's goal trim")
    args = ap.parse_args(argv)
    loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=args.yaw == "on"),
                             trim=TrimConfig(source=args.trim))  # fmt: skip
    devices = open_devices(load_device_config(args.devices), tof=loop_config.uses_tof)
    clock = WallClock()
    loop = OnboardLoop(devices, clock, loop_config, controller=None)
    loop.controller = make_controller(args.controller, loop.buffers, loop_config.limits, args.seed, loop_config.trim)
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
