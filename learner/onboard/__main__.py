"""The onboard program, as it starts on the drone's Raspberry Pi:

    python -m learner.onboard --devices learner/configs/drone.toml --controller pid --seconds 30 --goal 0 0 0

It opens the devices the config names, boots the FC link (and the ToF ring when the configuration uses it),
arms, flies the controller towards the goal marker in wall-clock time, lands under PID, disarms, and prints
one JSON line summarising the flight. The harness's real-time mode (`flyhil fly --realtime`, `flyhil evaluate
--realtime`) starts exactly this program in a separate process, with a device config that points at its pty,
its UDP port and, for the LiDAR configurations, its I2C server (`[tof] bus = "tcp:HOST:PORT"`).

SIGTERM ends the flight at the next 72 ms step (then the landing, unless --land off) and the summary is still
printed. The summary's "timing" holds the wall-clock figures a lockstep run cannot show, from the flight
phase: each step boundary's period and its jitter (|period - 72 ms|), how late each 9 ms tick woke, the
step's work (from the boundary's wake to the actions chosen) and the ToF ring's read within it, overruns
(steps whose work ran past the next tick), the age of each stream's newest sample at the step's end, the MSP
reply as the loop files it (from its command's newest request to the drain that finds it: MSP v1 has no
sequence numbers), the share of requests the FC never answered, and, with --msp-probe N, N pre-flight MSP
round trips polled every 0.2 ms. "timing_samples" has the samples themselves (ms), for pooling over flights.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections import defaultdict, deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from learner.config import from_toml
from learner.onboard.clock import WallClock
from learner.onboard.control import ControlLimits
from learner.onboard.devices import layout_path, load_device_config, open_devices
from learner.onboard.loop import HOVER_HEIGHT_M, FlightError, LoopConfig, OnboardLoop
from learner.onboard.msp import commands as msp
from learner.onboard.slot import TRIM_SOURCES, TrimConfig, make_controller
from learner.onboard.streams import CONFIGS, config_streams
from learner.onboard.tof_layout import read_layout
from learner.timing import STEP_S, SUB_STEP_S


class TimedClock(WallClock):
    """The wall clock, noting when each wait returned (the tick it waited for, and how late it woke)."""

    def __init__(self) -> None:
        super().__init__()
        self.ticks: list[tuple[float, float]] = []  # (target, woke)

    def wait_until(self, t: float) -> None:
        super().wait_until(t)
        self.ticks.append((t, self.now()))


class Timing:
    """The flight's wall-clock figures, gathered at the onboard program's edge (its clock, its MSP client's
    calls and the loop's on_step), so the loop itself is flown unchanged."""

    def __init__(self, loop: OnboardLoop, clock: TimedClock) -> None:
        self.loop, self.clock = loop, clock
        self.streams = [*config_streams(loop.config.config), "goal"]
        self.boundaries: list[float] = []  # when each step boundary's wait woke
        self.work: list[float] = []  # boundary wake to the step's end (actions chosen)
        self.overruns = 0
        self.ages: dict[str, list[float]] = {name: [] for name in self.streams}
        self.replies: list[float] = []
        self.probe: list[float] = []
        self._sent: dict[int, deque[float]] = defaultdict(deque)
        send_many, replies = loop.msp.send_many, loop.msp.replies

        self.msp_counts: dict[int, list[int]] = defaultdict(lambda: [0, 0])  # cmd -> [sent, answered]

        def timed_send(frames: list) -> None:
            now = clock.now()
            for cmd, _ in frames:
                self._sent[cmd].append(now)
                self.msp_counts[cmd][0] += 1
            send_many(frames)

        def timed_replies() -> list:
            frames = replies()
            now = clock.now()
            for f in frames:
                sent = self._sent.get(f.cmd)
                self.msp_counts[f.cmd][1] += 1
                if sent:  # MSP v1 has no sequence numbers and the FC may drop requests: timed from the newest
                    self.replies.append(now - sent[-1])
                    sent.clear()
            return frames

        loop.msp.send_many, loop.msp.replies = timed_send, timed_replies
        self.tof_poll: list[float] = []  # the ToF ring's read at each step (its share of the step's work)
        if loop.tof is not None:
            poll = loop.tof.poll

            def timed_poll():
                t0 = time.monotonic()
                try:
                    return poll()
                finally:
                    self.tof_poll.append(time.monotonic() - t0)

            loop.tof.poll = timed_poll

    def probe_msp(self, n: int, timeout_s: float = 0.05) -> None:
        """n MSP_ATTITUDE round trips, the reply polled every 0.2 ms (before the flight's own traffic)."""
        for _ in range(n):
            t0 = time.monotonic()
            self.loop.msp.send(msp.MSP_ATTITUDE)
            while time.monotonic() - t0 < timeout_s:
                if any(f.cmd == msp.MSP_ATTITUDE for f in self.loop.msp.replies()):
                    self.probe.append(time.monotonic() - t0)
                    break
                time.sleep(0.0002)
        self._sent.clear()
        self.replies.clear()

    def on_step(self, rec, window) -> None:
        now = self.clock.now()
        target, woke = self.clock.ticks[-1] if self.clock.ticks else (rec.t_s, rec.t_s)
        woke = woke if target == rec.t_s else rec.t_s
        if not self.boundaries:
            self._first_tick = len(self.clock.ticks) - 1
        self.boundaries.append(woke)
        self.work.append(now - woke)
        self.overruns += now > rec.t_s + SUB_STEP_S
        for name in self.streams:
            latest = self.loop.streams.buffers[name].latest()
            self.ages[name].append(now - latest[0] if latest is not None else math.nan)

    def samples_ms(self) -> dict:
        ms = lambda xs: [round(x * 1000.0, 3) for x in xs]  # noqa: E731
        periods = [b - a for a, b in zip(self.boundaries, self.boundaries[1:], strict=False)]
        first = getattr(self, "_first_tick", len(self.clock.ticks))
        late = [woke - t for t, woke in self.clock.ticks[first:]]
        return {
            "step_period": ms(periods),
            "period_jitter": ms(abs(p - STEP_S) for p in periods),
            "tick_late": ms(late),
            "step_work": ms(self.work),
            "tof_poll": ms(self.tof_poll),
            "msp_reply": ms(self.replies),
            "msp_rtt": ms(self.probe),
            **{f"age_{name}": ms(v) for name, v in self.ages.items()},
        }

    def summary(self, samples: dict) -> dict:
        def stats(xs: list[float]) -> dict:
            xs = [x for x in xs if math.isfinite(x)]
            if not xs:
                return {"n": 0}
            return {"n": len(xs), "p50": round(float(np.percentile(xs, 50)), 3),
                    "p99": round(float(np.percentile(xs, 99)), 3), "max": round(max(xs), 3)}  # fmt: skip

        out = {key: stats(xs) for key, xs in samples.items()}
        out["overruns"] = self.overruns
        out["msp_sent_answered"] = {str(k): v for k, v in sorted(self.msp_counts.items())}
        sent = sum(v[0] for v in self.msp_counts.values())
        out["msp_unanswered"] = round(1.0 - sum(min(v) for v in self.msp_counts.values()) / max(sent, 1), 4)
        out["missed_ticks"] = sum(x > SUB_STEP_S * 1000.0 for x in samples["tick_late"])
        return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="learner.onboard", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--devices", required=True, help="device config (TOML)")
    ap.add_argument("--controller", default="pid", help="'pid' or a learnt controller's checkpoint")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--goal", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                    help="the goal marker; the drone hovers 1 m above it")  # fmt: skip
    ap.add_argument("--goal-yaw", type=float, default=0.0, metavar="DEG", help="the goal yaw (yaw on)")
    ap.add_argument("--yaw", choices=("off", "on"), default="off")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trim", choices=TRIM_SOURCES, help="a learnt controller's goal trim source (default: auto)")
    ap.add_argument("--trim-config", type=Path, metavar="TOML",
                    help="a file whose [trim] table sets the goal trim, as [trim.room]: the cage")  # fmt: skip
    ap.add_argument(
        "--land",
        choices=("on", "off"),
        default="on",
        help="land under PID and disarm after the flight (off: stop flying, as evaluate's flights do)",
    )
    ap.add_argument("--msp-probe", type=int, default=0, metavar="N",
                    help="time N MSP round trips before the flight (the summary's timing.msp_rtt)")  # fmt: skip
    args = ap.parse_args(argv)
    trim = from_toml(TrimConfig, args.trim_config, "trim") if args.trim_config else TrimConfig()
    loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=args.yaw == "on"),
                             trim=replace(trim, source=args.trim or trim.source))  # fmt: skip
    device_config = load_device_config(args.devices)
    layout = read_layout(layout_path(device_config.tof.layout)) if loop_config.uses_tof else None
    controller = make_controller(args.controller, loop_config.limits, args.seed, loop_config.trim, layout)
    devices = open_devices(device_config, tof=loop_config.uses_tof)
    clock = TimedClock()
    loop = OnboardLoop(devices, clock, loop_config, controller)
    timing = Timing(loop, clock)
    half = math.radians(args.goal_yaw) / 2
    goal = np.array([*args.goal[:2], args.goal[2] + HOVER_HEIGHT_M, math.cos(half), 0.0, 0.0, math.sin(half)])
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))

    def on_step(rec, window) -> bool:
        timing.on_step(rec, window)
        return bool(stop)

    try:
        timing.probe_msp(args.msp_probe)
        identity, records = loop.mission(args.seconds, goal, on_step=on_step, land=args.land == "on")
    except (FlightError, OSError) as e:  # OSError: a device that failed at boot (a lost I2C link, say)
        samples = timing.samples_ms()
        print(json.dumps({"ok": False, "error": f"{type(e).__name__}: {e}" if isinstance(e, OSError) else str(e),
                          "timing": timing.summary(samples), "timing_samples": samples}), flush=True)  # fmt: skip
        return 1
    finally:
        devices.mocap.close()
    heights = [float(r.position[2]) for r in records]
    samples = timing.samples_ms()
    faults = loop.tof.faults if loop.tof is not None else {}
    print(json.dumps({
        "ok": True,
        "fc": identity,
        "steps": len(records),
        "final_position_m": [float(v) for v in records[-1].position] if records else None,
        "heights_m": heights,
        "stale_steps": sum(bool(r.stale) for r in records),
        "controller_fault": loop.controller_fault,
        "tof_faults": [str(f) for f in faults.values()],
        "stopped": bool(stop),
        "timing": timing.summary(samples),
        "timing_samples": samples,
    }), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
