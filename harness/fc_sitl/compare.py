"""The emulated Betaflight against its SITL, trace for trace: the same airframe, start and RC, flown by both.

One scripted session per backend, RC sent as MSP_SET_RAW_RC at 100 Hz on the FC's UART (the World's pipe,
115200 baud), as the onboard loop sends it: boot on the floor, MSP requests, arming, a climb, angle-mode steps
on roll and pitch at two sizes, yaw-rate steps, throttle steps, then RC loss (failsafe) and disarming.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from harness.fc_sitl.backend import MspFrames, msp_v1

MSP_SET_RAW_RC = 200
REQUESTS = {  # the MSP requests asked of both, on the floor before arming
    "API_VERSION": 1, "FC_VARIANT": 2, "FC_VERSION": 3, "BOARD_INFO": 4, "BUILD_INFO": 5, "NAME": 10,
    "MODE_RANGES": 34, "FEATURE_CONFIG": 36, "BOARD_ALIGNMENT_CONFIG": 38, "CURRENT_METER_CONFIG": 40,
    "MIXER_CONFIG": 42, "RX_CONFIG": 44, "FAILSAFE_CONFIG": 75, "RXFAIL_CONFIG": 77, "STATUS": 101,
    "RAW_IMU": 102, "MOTOR": 104, "RC": 105, "ATTITUDE": 108, "ALTITUDE": 109, "ANALOG": 110,
    "RC_TUNING": 111, "PID": 112, "BOXNAMES": 116, "MISC": 114, "BOXIDS": 119, "MOTOR_CONFIG": 131,
    "BATTERY_STATE": 130, "STATUS_EX": 150, "UID": 160, "ACC_TRIM": 240, "ADVANCED_CONFIG": 90,
    "FILTER_CONFIG": 92, "PID_ADVANCED": 94, "SENSOR_CONFIG": 96, "ARMING_CONFIG": 61, "RX_MAP": 64,
}  # fmt: skip
MID, LOW, HIGH = 1500, 1000, 2000
ARM_AT_S, CLIMB_AT_S = 5.5, 6.0
STEP_S, REST_S = 0.8, 1.2


@dataclass
class Segment:
    name: str
    start_s: float
    end_s: float
    rc: tuple[int, int, int, int]  # roll, pitch, throttle, yaw


def schedule() -> tuple[list[Segment], float, float]:
    """The scripted RC: segments of (roll, pitch, throttle, yaw) while armed, then RC loss. Returns (segments,
    when RC stops, the session's end)."""
    hover = 1500
    segs = [Segment("floor", 0.0, ARM_AT_S, (MID, MID, LOW, MID)), Segment("armed", ARM_AT_S, CLIMB_AT_S,
            (MID, MID, LOW, MID)), Segment("climb", CLIMB_AT_S, 8.0, (MID, MID, 1600, MID)),
            Segment("hover", 8.0, 9.0, (MID, MID, hover, MID))]  # fmt: skip
    t = 9.0
    for axis, name in ((0, "roll"), (1, "pitch")):
        for d in (45, 136):  # 5 and 15 degrees of the 55-degree angle limit
            for sign in (1, -1):
                rc = [MID, MID, hover, MID]
                rc[axis] = MID + sign * d
                segs.append(Segment(f"{name} {sign * d * 55 / 500:+.0f} deg", t, t + STEP_S, tuple(rc)))
                segs.append(Segment("rest", t + STEP_S, t + STEP_S + REST_S, (MID, MID, hover, MID)))
                t += STEP_S + REST_S
    for d in (100, 250):
        for sign in (1, -1):
            segs.append(Segment(f"yaw {sign * d:+d}", t, t + STEP_S, (MID, MID, hover, MID + sign * d)))
            segs.append(Segment("rest", t + STEP_S, t + STEP_S + REST_S, (MID, MID, hover, MID)))
            t += STEP_S + REST_S
    for thr in (1600, 1400):
        segs.append(Segment(f"throttle {thr}", t, t + STEP_S, (MID, MID, thr, MID)))
        segs.append(Segment("rest", t + STEP_S, t + STEP_S + REST_S, (MID, MID, hover, MID)))
        t += STEP_S + REST_S
    rc_loss = t
    return segs, rc_loss, rc_loss + 3.0


@dataclass
class Session:
    backend: str
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    traces: dict[str, np.ndarray] = field(default_factory=dict)
    replies: dict[str, bytes] = field(default_factory=dict)
    reply_steps: dict[str, int] = field(default_factory=dict)
    armed_at_s: float | None = None
    disarmed_at_s: float | None = None
    wall_s: float = 0.0
    sim_s: float = 0.0
    identity: str = ""


class _Link:
    """An MSP client on the World's pipe that reads the replies as they arrive."""

    def __init__(self, world) -> None:
        self.world = world
        self.frames = MspFrames(b">!")
        self.buf = bytearray()

    def poll(self) -> None:
        data = self.world.pipe.read()
        if data:
            self.buf += data
            self.frames.feed(data)

    def request(self, cmd: int, payload: bytes = b"", max_steps: int = 400) -> tuple[bytes, int]:
        self.buf.clear()
        want = self.frames.count + 1
        self.world.pipe.write(msp_v1(cmd, payload))
        for k in range(max_steps):
            self.world.step()
            self.poll()
            if self.frames.count >= want:
                i = self.buf.find(b"$M")
                n = self.buf[i + 3]
                return bytes(self.buf[i + 5 : i + 5 + n]), k + 1
        raise TimeoutError(f"no reply to MSP {cmd}")


def fly_session(backend: str, sitl: str | None = None, seed: int = 0) -> Session:
    from harness.sim import Start
    from harness.world import World, WorldConfig

    board = None
    if backend == "sitl":
        from harness.fc_sitl.backend import sitl_factory

        board = sitl_factory(sitl)
    world = World(WorldConfig(tof_enabled=False), Start(position_m=(0.0, 0.0, None)), seed=seed, board=board)
    s = Session(backend)
    link = _Link(world)
    segs, rc_loss, end = schedule()
    dt = world.sim.config.dt_s
    rows: list[tuple] = []
    wall0 = time.perf_counter()
    try:
        # Boot: 2 s on the floor, then the requests.
        world.run_until(2.0)
        link.poll()
        for name, cmd in REQUESTS.items():
            s.replies[name], s.reply_steps[name] = link.request(cmd)
        if backend == "sitl":
            s.identity = "Betaflight 3.5.7 SITL"
        else:
            s.identity = "emulated Betaflight 3.5.7"
        t0 = world.time_s
        next_rc = t0
        seg_i = 0
        status_every = round(0.02 / dt)
        k = 0
        armed = False
        while world.time_s < end:
            t = world.time_s
            while seg_i + 1 < len(segs) and t >= segs[seg_i].end_s:
                seg_i += 1
            seg = segs[seg_i]
            aux1 = HIGH if ARM_AT_S <= t < end - 1.0 else LOW
            if t >= next_rc - 1e-9:
                next_rc += 0.01
                if t < rc_loss or t >= end - 1.0:  # RC lost for 2 s, then back with the arm switch low
                    r, p, thr, y = seg.rc if t < rc_loss else (MID, MID, LOW, MID)
                    payload = struct.pack("<8H", r, p, thr, y, aux1, HIGH, LOW, LOW)
                    world.pipe.write(msp_v1(MSP_SET_RAW_RC, payload))
            world.step()
            link.poll()
            k += 1
            st = world.sim.state()
            rows.append((t, *np.degrees(st.rpy_rad), *np.degrees(st.body_rates_rps), st.position_m[2],
                         st.velocity_mps[2], *_motors(world)))  # fmt: skip
            # Armed: the motors spin (both backends give 0 disarmed and at least the idle armed).
            now_armed = any(m > 0.0 for m in _motors(world)) if k % status_every == 0 else armed
            if now_armed and not armed and s.armed_at_s is None:
                s.armed_at_s = t
            if armed and not now_armed:
                s.disarmed_at_s = t
            armed = now_armed
        s.wall_s = time.perf_counter() - wall0
        s.sim_s = world.time_s
    finally:
        world.close()
    a = np.array(rows)
    s.t = a[:, 0]
    names = ["roll_deg", "pitch_deg", "yaw_deg", "p_dps", "q_dps", "r_dps", "z_m", "vz_mps", "m1", "m2", "m3", "m4"]
    s.traces = {n: a[:, i + 1] for i, n in enumerate(names)}
    return s


def _motors(world) -> tuple[float, ...]:
    """The motor commands the sim flies with (JSBSim's fcs/motor-cmd-n), whichever FC set them."""
    fdm = world.sim.fdm
    return tuple(fdm[f"fcs/motor-cmd-{i}"] for i in range(1, 5))


def errors(a: Session, b: Session, t_from: float, t_to: float) -> dict[str, tuple[float, float]]:
    n = min(len(a.t), len(b.t))
    sel = (a.t[:n] >= t_from) & (a.t[:n] < t_to)
    out = {}
    for name in a.traces:
        x, y = a.traces[name][:n][sel], b.traces[name][:n][sel]
        d = x - y
        if name == "yaw_deg":
            d = (d + 180) % 360 - 180
        out[name] = (float(np.sqrt(np.mean(d**2))), float(np.max(np.abs(d))))
    return out


def step_metrics(s: Session, seg: Segment, channel: str, target: float) -> dict[str, float]:
    sel = (s.t >= seg.start_s) & (s.t < seg.end_s)
    x = s.traces[channel][sel]
    t = s.t[sel] - seg.start_s
    x0 = x[0]
    resp = x - x0
    goal = target
    rise = next((float(t[i]) for i in range(len(resp)) if abs(resp[i]) >= 0.9 * abs(goal)), math.nan)
    return {"end": float(resp[-1]), "peak": float(resp[np.argmax(np.abs(resp))]), "rise90_s": rise}


CHANNELS = ("roll_deg", "pitch_deg", "r_dps", "z_m", "vz_mps", "m1", "m2", "m3", "m4")
# Stated tolerances (RMS, max) per channel over the armed flight, before RC loss.
TOLERANCE = {"roll_deg": (1.0, 3.0), "pitch_deg": (1.0, 3.0), "r_dps": (5.0, 25.0), "z_m": (0.05, 0.15),
             "vz_mps": (0.05, 0.2), "m1": (0.02, 0.1), "m2": (0.02, 0.1), "m3": (0.02, 0.1),
             "m4": (0.02, 0.1)}  # fmt: skip


def write_report(emu: Session, sitl: Session, out_dir, command: str) -> str:
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    segs, rc_loss, _end = schedule()
    err = errors(emu, sitl, ARM_AT_S, rc_loss)
    lines = ["# The emulated Betaflight 3.5.7 against its SITL, trace for trace", "",
             f"Made by `{command}`. The same airframe, start (on the floor at the cage centre), seed and RC "
             "(MSP_SET_RAW_RC at 100 Hz on the FC's UART), flown once by each backend; the SITL in lockstep "
             "through the time shim. Traces are the sim's truth at 2 kHz.", "",
             "## Error between the traces (armed flight, before RC loss)", "",
             "| channel | RMS | max | tolerance (RMS / max) | within |", "|---|---|---|---|---|"]  # fmt: skip
    for ch in CHANNELS:
        r, m = err[ch]
        tr, tm = TOLERANCE[ch]
        lines.append(f"| {ch} | {r:.4g} | {m:.4g} | {tr} / {tm} | {'yes' if r <= tr and m <= tm else '**no**'} |")
    lines += ["", "## Steps", "", "| step | emulated end | SITL end | emulated 90 % rise (s) | SITL 90 % rise (s) |",
              "|---|---|---|---|---|"]  # fmt: skip
    for seg in segs:
        if seg.name.startswith(("roll", "pitch")):
            ch = "roll_deg" if seg.name.startswith("roll") else "pitch_deg"
            target = float(seg.name.split()[1]) * (1 if ch == "roll_deg" else -1)
        elif seg.name.startswith("yaw"):
            ch, target = "r_dps", float(seg.name.split()[1]) * 0.0 + 1.0
        elif seg.name.startswith("throttle"):
            ch, target = "vz_mps", 0.1
        else:
            continue
        a, b = step_metrics(emu, seg, ch, target), step_metrics(sitl, seg, ch, target)
        lines.append(f"| {seg.name} ({ch}) | {a['end']:+.3f} | {b['end']:+.3f} | {a['rise90_s']:.3f} | "
                     f"{b['rise90_s']:.3f} |")  # fmt: skip
    lines += ["", "## Arming, failsafe, disarming", "",
              f"- armed (motors spinning) at: emulated {emu.armed_at_s} s, SITL {sitl.armed_at_s} s (arm switch at "
              f"{ARM_AT_S} s)",
              f"- RC stops at {rc_loss:.2f} s; motors stop (failsafe, then disarm) at: emulated {emu.disarmed_at_s} s, "
              f"SITL {sitl.disarmed_at_s} s", "",
              "## MSP replies to the same requests (on the floor, 2 s after boot)", "",
              "| request | same | emulated | SITL | steps to reply (emulated / SITL) |",
              "|---|---|---|---|---|"]  # fmt: skip
    for name in REQUESTS:
        a, b = emu.replies.get(name, b""), sitl.replies.get(name, b"")
        same = "yes" if a == b else "no"
        lines.append(f"| {name} | {same} | `{a.hex()[:48]}` | `{b.hex()[:48]}` | {emu.reply_steps.get(name)} / "
                     f"{sitl.reply_steps.get(name)} |")  # fmt: skip
    lines += ["", "## Timing", "",
              f"- emulated: {emu.sim_s:.1f} s simulated in {emu.wall_s:.1f} s wall "
              f"({emu.sim_s / emu.wall_s:.2f}x real time)",
              f"- SITL (lockstep): {sitl.sim_s:.1f} s simulated in {sitl.wall_s:.1f} s wall "
              f"({sitl.sim_s / sitl.wall_s:.2f}x real time)", ""]  # fmt: skip
    # Figures.
    fig, axes = plt.subplots(5, 1, figsize=(12, 14), sharex=True)
    for ax, chs in zip(
        axes, (("roll_deg", "pitch_deg"), ("r_dps",), ("z_m",), ("m1", "m3"), ("m2", "m4")), strict=True
    ):
        for ch in chs:
            ax.plot(emu.t, emu.traces[ch], lw=0.8, label=f"{ch} emulated")
            ax.plot(sitl.t, sitl.traces[ch], lw=0.8, ls="--", label=f"{ch} SITL")
        ax.legend(loc="upper right", fontsize=7)
        ax.axvline(rc_loss, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time since boot (s)")
    fig.tight_layout()
    fig.savefig(out / "traces.png", dpi=90)
    plt.close(fig)
    fig, axes = plt.subplots(2, 4, figsize=(14, 6))
    steps = [s for s in segs if s.name.startswith(("roll", "pitch"))]
    for ax, seg in zip(axes.flat, steps, strict=False):
        ch = "roll_deg" if seg.name.startswith("roll") else "pitch_deg"
        for sess, ls in ((emu, "-"), (sitl, "--")):
            sel = (sess.t >= seg.start_s - 0.1) & (sess.t < seg.end_s + 0.4)
            ax.plot(sess.t[sel] - seg.start_s, sess.traces[ch][sel], ls=ls, label=sess.backend)
        ax.set_title(seg.name, fontsize=9)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "angle_steps.png", dpi=90)
    plt.close(fig)
    lines += ["![traces](sitl/traces.png)", "", "![angle steps](sitl/angle_steps.png)", ""]
    return "\n".join(lines)
