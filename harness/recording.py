"""A flight as a rerun recording (.rrd): open it with `rerun FILE.rrd` to replay it; its blueprint opens on the
cage, the errors and the belief-versus-truth plots.

Everything is on the timeline `flight_time` (seconds from the controller's first 72 ms step; the fault specs'
clock). Truth, in every recording:
  world/cage, world/cage/foil       the cage's walls as a box, and the 1.2 m foil band (static)
  world/drone, world/drone/body     the drone's true pose (a transform) with its body axes
  world/trail                       where it has been, the last 10 s
  world/goal                        the goal (the pose to hover at) and its success ball, each time it moves
  world/explore_target              the PID explorer's random target (`flyhil collect` with the explorer)
  commands/{roll,pitch,yaw,throttle}  the first of the step's 8 sub-actions flown (normalised)
  actions/flown                     all 8 sub-actions of each step, each at the 9 ms tick it was flown, 4 series
  error/position_m, error/yaw_deg   position and yaw error against the goal
What a learnt controller believed (harness/belief.py), beside the truth:
  world/belief/drone(/body)         the read-out pose (position, yaw) as a ghost drone
  world/belief/error                a line from the true position to the read-out one
  world/belief/goal_seen            the goal the policy was handed, after the trim
  world/belief/imagined/mean, .../samples   the imagined trajectory under the policy over its horizon, from the
                                    filtered state, with the means and as a fan of samples, every 7 steps
  world/belief/tof_fix              the position the ToF ranges fix (trim source "tof")
  belief/position/{x,y,z}, belief/velocity/{x,y,z}, belief/yaw_deg   truth and read-out, two series each
  belief/error/{position_m,velocity_mps,yaw_deg}   read-out minus truth
  belief/goal/{x,y,z}               the goal and the goal the policy saw
  belief/relative_goal              the relative-goal features the policy saw (goal minus position, velocity,
                                    heading frame; with relative_yaw the yaw error's cosine and sine)
  belief/imagined/spread_m          the fan's spread at the horizon (z_spread: of the latent, every model)
  belief/latent/{z_norm,s_norm}     the filtered state's size
  trim/offset_m (x, y, z), trim/gate (1 integrating, 0 holding), trim/position_error_m (the trim's measured
                                    position against the truth)
Sensors (ToF configurations), per ray i of the 24:
  world/tof/measured                arrows as long as the measured ranges, coloured by range status
                                    (a 5 cm stub where no range is valid)
  world/tof/true                    lines along each boresight as long as the true range: the nearest surface in
                                    the sensor's cone at the true pose now (the emulation's range before its noise,
                                    offset and reach)
  tof/measured_m, tof/true_m, tof/status   24 series each
The onboard loop's view:
  loop/stream_age_ms                age of each of the configuration's streams' newest sample at the step's end
  loop/stale                        streams the step flagged stale (battery aside)
  loop/safe_mode                    0 normal, 1 hover (controller bypassed), 2 land
  loop/late_ms, loop/missed_deadlines   how late the controller's answer came (world time at the step's end
                                    minus the step's time), and the count of steps whose answer missed the next
                                    9 ms tick
  loop/faults_active                how many of the flight's faults are active
  events                            text log: each fault's start and end, safe-mode changes, missed deadlines,
                                    notes (a model without a readout)
  notes                             a static text: the controller, the trim source, the ToF status colours
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from harness.cage import CageConfig

CHANNELS = ("roll", "pitch", "yaw", "throttle")
SAFE_MODES = {"": 0, "hover": 1, "land": 2}
SUB_STEP_S = 0.009
IMAGINE_EVERY = 7  # steps: about 0.5 s
TRAIL_STEPS = 139  # the trail: the last 10 s
STUB_M = 0.05  # a ray without a valid range
FAN_SAMPLES = 4
# ULD range status -> colour: -1 not read yet, 0 valid, 1 sigma fail, 2 signal fail, 4 out of bounds, 7 wrap-around.
STATUS_COLOURS = {-1: (128, 128, 128), 0: (0, 200, 0), 1: (240, 220, 0), 2: (255, 140, 0), 4: (220, 0, 220),
                  7: (140, 0, 255)}  # fmt: skip
OTHER_STATUS = (230, 0, 0)
LOST = (90, 0, 0)  # a part that stopped answering
AXES = ("x", "y", "z")
BODY = [[0.15, 0, 0], [0, 0.15, 0], [0, 0, 0.15]]


def blueprint() -> rrb.Blueprint:
    """The viewer's layout: the cage on the left, the errors and the belief-versus-truth plots on the right."""
    plots = rrb.Tabs(
        rrb.TimeSeriesView(origin="/belief/position", name="position: truth vs belief"),
        rrb.TimeSeriesView(origin="/belief/velocity", name="velocity: truth vs belief"),
        rrb.TimeSeriesView(contents="/belief/yaw_deg", name="yaw: truth vs belief"),
        rrb.TimeSeriesView(origin="/belief/goal", name="goal vs goal seen"),
        rrb.TimeSeriesView(origin="/trim", name="trim"),
        rrb.TimeSeriesView(contents=["/actions/**", "/commands/**"], name="actions"),
        rrb.TimeSeriesView(origin="/tof", name="ToF"),
        rrb.TimeSeriesView(origin="/loop", name="loop"),
        rrb.TimeSeriesView(
            contents=["/belief/relative_goal", "/belief/latent/**", "/belief/imagined/**"], name="policy inputs"
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="cage: truth and belief"),
                rrb.Horizontal(
                    rrb.TextLogView(origin="/events", name="events"),
                    rrb.TextDocumentView(origin="/notes", name="notes"),
                ),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/error", name="error to the goal"),
                rrb.TimeSeriesView(origin="/belief/error", name="belief error (read-out - truth)"),
                plots,
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _yaw_error(a, b):
    return np.abs((np.asarray(a) - b + np.pi) % (2 * np.pi) - np.pi)


class FlightRecording:
    """One flight's recording. Wire it into harness.flight.fly: `attach_world` as on_world, `attach_loop` as
    on_loop, and `log_step` from on_step; then `save`. `faults`: the flight's fault specs, for their events.

    Each step only keeps copies (numpy arrays, the controller's state); `save` computes the belief in batches
    (harness/belief.py) and sends every entity's rows at once (rerun's send_columns), so recording costs a flight
    little (benchmarks/bench_recording.py)."""

    def __init__(self, name: str, cage: CageConfig | None = None, success_radius_m: float = 0.30,
                 faults: Sequence = ()) -> None:  # fmt: skip
        self.rec = rr.RecordingStream("flyhil", recording_id=name)
        self.rec.set_time("flight_time", duration=0.0)
        self.cage = cage or CageConfig()
        self.name = name
        self.success_radius_m = success_radius_m
        self.faults = tuple(faults)
        self.world = None
        self.loop = None
        self.probe = None
        self.streams: list[str] = []
        self.failed = ""  # why the recording stopped, if it did
        self._notes: list[str] = [f"# {name}"]
        self._steps: list[dict] = []  # per step: what the truth, the sensors and the loop showed
        self._events: list[tuple[float, str, str]] = []  # (t, level, text)
        self._safe_mode = ""
        self._missed = 0

    # -- wiring ---------------------------------------------------------------------------------------
    def attach_world(self, world) -> None:
        self.world = world

    def attach_loop(self, loop) -> None:
        """The onboard loop, before it boots: its streams, its ToF driver and its controller are read each step."""
        from harness.belief import BeliefProbe, learnt
        from learner.onboard.streams import config_streams

        self.loop = loop
        self.streams = list(config_streams(loop.config.config))
        flier = getattr(loop.controller, "_controller", loop.controller)
        self._notes.append(f"configuration: {loop.config.config}; controller: {type(flier).__name__}")
        controller = learnt(loop.controller)
        if controller is not None:
            self.probe = BeliefProbe(controller, samples=FAN_SAMPLES, every=IMAGINE_EVERY)
            relative = getattr(controller, "relative_position", "?")
            fan = f"{self.probe.horizon} steps, {FAN_SAMPLES} samples every {IMAGINE_EVERY} steps"
            self._notes.append(f"trim source: {controller.trim_source}; relative position: {relative}; imagined: {fan}")
            if self.probe.note:
                self._events.append((0.0, "INFO", self.probe.note))
                self._notes.append(self.probe.note)
        if loop.tof is not None:
            legend = ", ".join(f"{k} {v}" for k, v in STATUS_COLOURS.items())
            self._notes.append(f"ToF range status colours (RGB): {legend}; others {OTHER_STATUS}; lost {LOST}")

    def hooks(self, on_step=None) -> dict:
        """fly()'s on_world, on_loop and on_step for this recording (its time from the first step); `on_step`, a
        caller's own, is called after it and its answer returned."""
        t0: list[float] = []

        def step(record, window):
            t0[:] = t0 or [record.t_s]
            self.log_step(record.t_s - t0[0], record, window)
            return on_step(record, window) if on_step is not None else None

        return {"on_world": self.attach_world, "on_loop": self.attach_loop, "on_step": step}

    # -- each step ------------------------------------------------------------------------------------
    def log_step(self, t: float, record, window, state=None) -> None:
        """One 72 ms step at `t` s of flight: `record` and `window` as fly's on_step gets them; `state` the sim's
        state now (read from the world when not given). A recording that fails never fails its flight: the
        error goes into `events` (and a warning), and the recording stops there."""
        if self.failed:
            return
        try:
            self._keep_step(t, record, state if state is not None else self.world.sim.state())
        except Exception as e:  # a bug here must not change the flight's result
            self._fail(t, e)

    def _fail(self, t: float, e: Exception) -> None:
        self.failed = f"{type(e).__name__}: {e}"
        self._events.append((t, "ERROR", f"recording stopped: {self.failed}"))
        warnings.warn(f"{self.name}: recording stopped at {t:.2f} s: {self.failed}", stacklevel=3)

    def _keep_step(self, t: float, record, state) -> None:
        step = {"t": t, "position": state.position_m, "quaternion": state.quaternion, "velocity": state.velocity_mps,
                "yaw": state.rpy_rad[2], "goal": record.goal.copy(), "actions": record.actions.copy()}  # fmt: skip
        loop = self.loop
        if loop is not None:
            buffers = loop.streams.buffers
            ages = []
            for name in self.streams:
                latest = buffers[name].latest()
                ages.append((record.t_s - latest[0]) * 1000 if latest is not None else math.nan)
            late = max(0.0, self.world.time_s - record.t_s)
            step.update(ages=ages, stale=len([s for s in record.stale if s != "battery"]),
                        safe_mode=SAFE_MODES.get(record.safe_mode, 3), late_ms=late * 1000)  # fmt: skip
            if record.safe_mode != self._safe_mode:
                what = f"safe mode: {record.safe_mode}" if record.safe_mode else "safe mode ends"
                self._events.append((t, "WARN", f"{what} (stale: {', '.join(record.stale) or 'none'})"))
                self._safe_mode = record.safe_mode
            if late >= SUB_STEP_S - 1e-9:
                self._missed += 1
                self._events.append((t, "WARN", f"missed deadline: the answer came {late * 1000:.1f} ms late"))
            step["missed"] = self._missed
            if self.faults:
                step["faults"] = sum(f.active(t) for f in self.faults)
            if loop.tof is not None and self.world.ring is not None:
                self._keep_tof(step)
            target = getattr(getattr(loop.controller, "targets", None), "target", None)
            if target is not None:
                step["target"] = np.array(target.position, np.float64)
        self._steps.append(step)
        if self.probe is not None:
            self.probe.after_step(t, record)

    def _keep_tof(self, step: dict) -> None:
        ring, tof = self.world.ring, self.loop.tof
        latest = self.loop.streams.buffers["lidar"].latest()
        n = len(ring.layout.sensors)
        origins, axes, true = np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
        for i in range(n):  # the nearest surface in the cone: the emulation's range before its noise
            origins[i], dirs = ring.rays(i)
            axes[i] = ring.sensor_pose(i)[1]
            true[i] = ring.scene.cast(origins[i], dirs)[0].min()
        step.update(tof_measured=latest[1].copy() if latest is not None else np.full(n, np.nan), tof_true=true,
                    tof_status=np.array(getattr(tof, "_status", np.full(n, 255)), np.int64),
                    tof_lost=sorted(getattr(tof, "faults", {})), tof_origins=origins, tof_axes=axes)  # fmt: skip

    # -- the end --------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Every entity's rows, the fault events up to the flight's last step, the notes and the blueprint; then
        the file."""
        rec = self.rec
        if self._steps and not self.failed:
            try:
                self._send_truth()
                if self.loop is not None:
                    self._send_loop()
                if self.probe is not None:
                    self._send_belief()
            except Exception as e:  # as in log_step
                self._fail(self._steps[-1]["t"], e)
        self._send_static()
        last_t = self._steps[-1]["t"] if self._steps else 0.0
        events = list(self._events)
        from harness.faults import KINDS

        for f in self.faults:
            kind = KINDS[f.kind]
            severity = f", {kind.severity} {f.severity:g}" if kind.severity_range is not None else ""
            if f.start_s <= last_t:
                events.append((f.start_s, "ERROR", f"fault {f.label} starts{severity}"))
            if math.isfinite(f.end_s) and f.end_s <= last_t:
                events.append((f.end_s, "INFO", f"fault {f.label} ends"))
        for t, level, text in sorted(events, key=lambda e: e[0]):
            rec.set_time("flight_time", duration=float(t))
            rec.log("events", rr.TextLog(text, level=level))
        rec.log("notes", rr.TextDocument("\n\n".join(self._notes), media_type=rr.MediaType.MARKDOWN), static=True)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path), default_blueprint=blueprint())
        rec.disconnect()  # flushes, and writes the footer a reader's manifest needs

    def _column(self, entity: str, t: np.ndarray, columns) -> None:
        self.rec.send_columns(entity, indexes=[rr.TimeColumn("flight_time", duration=t)], columns=columns)

    def _scalars(self, entity: str, t: np.ndarray, values) -> None:
        self._column(entity, t, rr.Scalars.columns(scalars=np.asarray(values, np.float64)))

    def _steps_of(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        rows = [(s["t"], s[key]) for s in self._steps if key in s]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=np.float64)

    def _send_static(self) -> None:
        rec = self.rec
        (x0, x1), (y0, y1), (_, z1) = self.cage.bounds
        rec.log("world/cage", rr.Boxes3D(centers=[[0, 0, z1 / 2]], half_sizes=[[x1, y1, z1 / 2]]), static=True)
        foil = self.cage.foil_top_m
        rec.log("world/cage/foil", rr.LineStrips3D([[[x0, y0, foil], [x1, y0, foil], [x1, y1, foil],
                                                     [x0, y1, foil], [x0, y0, foil]]]), static=True)  # fmt: skip
        rec.log("world/drone/body", rr.Arrows3D(vectors=BODY, colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]),
                static=True)  # fmt: skip
        rec.log("world/goal", rr.Points3D.from_fields(radii=[self.success_radius_m], colors=[[255, 64, 64]]),
                static=True)  # fmt: skip
        rec.log("world/trail", rr.LineStrips3D.from_fields(colors=[[255, 255, 255]], radii=[0.004]), static=True)
        rec.log("actions/flown", rr.SeriesLines(names=list(CHANNELS)), static=True)
        if self.streams:
            rec.log("loop/stream_age_ms", rr.SeriesLines(names=self.streams), static=True)
        if self.probe is None:
            return
        belief, truth = [0, 170, 255], [200, 200, 200]
        for quantity in ("position", "velocity"):
            for axis in AXES:
                rec.log(f"belief/{quantity}/{axis}", rr.SeriesLines(names=[f"{axis} truth", f"{axis} belief"],
                                                                    colors=[truth, belief]), static=True)  # fmt: skip
        rec.log("belief/yaw_deg", rr.SeriesLines(names=["truth", "belief"], colors=[truth, belief]), static=True)
        for axis in AXES:
            lines = rr.SeriesLines(names=[f"{axis} goal", f"{axis} seen"], colors=[[255, 64, 64], [255, 180, 0]])
            rec.log(f"belief/goal/{axis}", lines, static=True)
        rec.log("trim/offset_m", rr.SeriesLines(names=list(AXES)), static=True)
        rec.log("world/belief/goal_seen", rr.Points3D.from_fields(radii=[0.03], colors=[[255, 180, 0]]), static=True)
        if self.probe.c.trim_source == "tof":
            rec.log("world/belief/tof_fix", rr.Points3D.from_fields(radii=[0.03], colors=[[0, 255, 255]]), static=True)
        if self.probe.has_readout:
            rec.log("world/belief/error", rr.LineStrips3D.from_fields(colors=[belief]), static=True)
            rec.log("world/belief/imagined/mean", rr.LineStrips3D.from_fields(colors=[belief], radii=[0.006]),
                    static=True)  # fmt: skip
            faint = rr.LineStrips3D.from_fields(colors=[[120, 200, 255]], radii=[0.002])
            rec.log("world/belief/imagined/samples", faint, static=True)
            ghost = rr.Arrows3D(vectors=BODY, colors=[[255, 150, 150], [150, 255, 150], [150, 150, 255]])
            rec.log("world/belief/drone/body", ghost, static=True)

    def _send_truth(self) -> None:
        steps = self._steps
        t = np.array([s["t"] for s in steps])
        pos = np.array([s["position"] for s in steps], np.float64)
        wxyz = np.array([s["quaternion"] for s in steps], np.float64)
        self._column("world/drone", t, rr.Transform3D.columns(translation=pos, quaternion=wxyz[:, [1, 2, 3, 0]]))
        strips = [pos[max(0, k + 1 - TRAIL_STEPS) : k + 1] for k in range(len(pos))]
        self._column("world/trail", t, rr.LineStrips3D.columns(strips=strips))
        goal = np.array([s["goal"] for s in steps], np.float64)
        moved = np.r_[True, np.any(goal[1:] != goal[:-1], axis=1)]
        self._column("world/goal", t[moved], rr.Points3D.columns(positions=goal[moved, :3]))
        actions = np.array([s["actions"] for s in steps], np.float64)  # (n, 8, 4)
        for i, name in enumerate(CHANNELS):
            self._scalars(f"commands/{name}", t, actions[:, 0, i])
        ticks = (t[:, None] + SUB_STEP_S * np.arange(actions.shape[1])).reshape(-1)
        self._scalars("actions/flown", ticks, actions.reshape(-1, len(CHANNELS)))
        self._scalars("error/position_m", t, np.linalg.norm(pos - goal[:, :3], axis=1))
        goal_yaw = 2 * np.arctan2(goal[:, 6], goal[:, 3])
        yaw = np.array([s["yaw"] for s in steps])
        self._scalars("error/yaw_deg", t, np.degrees(_yaw_error(yaw, goal_yaw)))

    def _send_loop(self) -> None:
        for key, entity in (("ages", "loop/stream_age_ms"), ("stale", "loop/stale"), ("safe_mode", "loop/safe_mode"),
                            ("late_ms", "loop/late_ms"), ("missed", "loop/missed_deadlines"),
                            ("faults", "loop/faults_active")):  # fmt: skip
            t, v = self._steps_of(key)
            if len(t):
                self._scalars(entity, t, v)
        t, target = self._steps_of("target")
        if len(t):
            self._column("world/explore_target", t, rr.Points3D.columns(positions=target))
            self.rec.log("world/explore_target", rr.Points3D.from_fields(radii=[0.05], colors=[[255, 0, 255]]),
                         static=True)  # fmt: skip
        steps = [s for s in self._steps if "tof_measured" in s]
        if not steps:
            return
        t = np.array([s["t"] for s in steps])
        measured = np.array([s["tof_measured"] for s in steps])
        true = np.array([s["tof_true"] for s in steps])
        status = np.array([s["tof_status"] for s in steps])
        origins = np.concatenate([s["tof_origins"] for s in steps])
        axes = np.concatenate([s["tof_axes"] for s in steps])
        n = measured.shape[1]
        colours = np.array([[STATUS_COLOURS.get(int(st), OTHER_STATUS) for st in row] for row in status], np.uint8)
        for k, s in enumerate(steps):
            colours[k, s["tof_lost"]] = LOST
        lengths = np.where(np.isfinite(measured), measured, STUB_M).reshape(-1, 1)
        arrows = rr.Arrows3D.columns(origins=origins, vectors=axes * lengths, colors=colours.reshape(-1, 3))
        self._column("world/tof/measured", t, arrows.partition([n] * len(t)))
        ends = origins + axes * true.reshape(-1, 1)
        self._column("world/tof/true", t, rr.LineStrips3D.columns(strips=list(np.stack([origins, ends], 1)))
                     .partition([n] * len(t)))  # fmt: skip
        self.rec.log("world/tof/true", rr.LineStrips3D.from_fields(colors=[[160, 160, 160]], radii=[0.003]),
                     static=True)  # fmt: skip
        self._scalars("tof/measured_m", t, measured)
        self._scalars("tof/true_m", t, true)
        self._scalars("tof/status", t, status)

    def _send_belief(self) -> None:
        b = self.probe.track()
        if b is None:
            return
        t = b.t
        by_t = {s["t"]: s for s in self._steps}
        true_pos = np.array([by_t[x]["position"] for x in t], np.float64)
        true_vel = np.array([by_t[x]["velocity"] for x in t], np.float64)
        true_yaw = np.array([by_t[x]["yaw"] for x in t], np.float64)
        self._scalars("belief/latent/z_norm", t, b.z_norm)
        self._scalars("belief/latent/s_norm", t, b.s_norm)
        self._column("world/belief/goal_seen", t, rr.Points3D.columns(positions=b.goal_seen[:, :3]))
        for i, axis in enumerate(AXES):
            self._scalars(f"belief/goal/{axis}", t, np.stack([b.goal[:, i], b.goal_seen[:, i]], 1))
        self._scalars("trim/offset_m", t, b.trim)
        self._scalars("trim/gate", t, b.gate.astype(np.float64))
        self._scalars("trim/position_error_m", t, np.linalg.norm(b.trim_position - true_pos, axis=1))
        fixed = np.all(np.isfinite(b.trim_position), axis=1)
        if self.probe.c.trim_source == "tof" and fixed.any():
            self._column("world/belief/tof_fix", t[fixed], rr.Points3D.columns(positions=b.trim_position[fixed]))
        if b.position is not None:
            half = b.yaw / 2
            xyzw = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], 1)
            self._column("world/belief/drone", t, rr.Transform3D.columns(translation=b.position, quaternion=xyzw))
            self._column("world/belief/error", t, rr.LineStrips3D.columns(strips=list(np.stack([true_pos, b.position],
                                                                                               1))))  # fmt: skip
            for i, axis in enumerate(AXES):
                self._scalars(f"belief/position/{axis}", t, np.stack([true_pos[:, i], b.position[:, i]], 1))
                self._scalars(f"belief/velocity/{axis}", t, np.stack([true_vel[:, i], b.velocity[:, i]], 1))
            self._scalars("belief/yaw_deg", t, np.degrees(np.stack([true_yaw, b.yaw], 1)))
            self._scalars("belief/error/position_m", t, np.linalg.norm(b.position - true_pos, axis=1))
            self._scalars("belief/error/velocity_mps", t, np.linalg.norm(b.velocity - true_vel, axis=1))
            self._scalars("belief/error/yaw_deg", t, np.degrees(_yaw_error(b.yaw, true_yaw)))
            self._scalars("belief/relative_goal", t, b.relative)
        if len(b.t_fan):
            self._scalars("belief/imagined/z_spread", b.t_fan, b.z_spread)
        if b.imagined is not None and len(b.t_fan):
            m, k = b.imagined.shape[:2]
            self._column("world/belief/imagined/mean", b.t_fan, rr.LineStrips3D.columns(strips=list(b.imagined_mean)))
            samples = rr.LineStrips3D.columns(strips=list(b.imagined.reshape(m * k, -1, 3))).partition([k] * m)
            self._column("world/belief/imagined/samples", b.t_fan, samples)
            self._scalars("belief/imagined/spread_m", b.t_fan, b.imagined[:, :, -1].std(1).mean(-1))


def read_recording(path: str | Path) -> dict[str, dict[str, list]]:
    """A recording read back with rerun's own reader (rerun.chunk.RrdReader): per entity path (without the
    leading '/'), its columns (component 'Archetype:field' -> one value list per row, and 'flight_time' in
    seconds), rows in time order; static entities have no 'flight_time'."""
    out: dict[str, dict[str, list]] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path.lstrip("/"), {})
        for name in batch.schema.names:
            if name.startswith("rerun.") or name == "log_time":
                continue
            values = batch.column(name).to_pylist()
            if name == "flight_time":
                values = [v.total_seconds() if hasattr(v, "total_seconds") else v / 1e9 for v in values]
            cols.setdefault(name, []).extend(values)
    for cols in out.values():
        if "flight_time" in cols:
            order = np.argsort(cols["flight_time"], kind="stable")
            for name, values in cols.items():
                if len(values) == len(order):
                    cols[name] = [values[i] for i in order]
    return out
