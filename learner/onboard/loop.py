"""The onboard 72 ms control loop (the paper's control-loop timing figure), as it runs on the drone.

Every 9 ms tick the loop sends one sub-action as MSP_SET_RAW_RC together with the telemetry requests
(MSP_ATTITUDE and MSP_RAW_IMU every tick, MSP_ANALOG every 44 ticks, about 400 ms), and files every reply
and mocap packet that has arrived into its stream buffer. Every 8 ticks (a 72 ms step boundary t) it reads the
ToF ring, assembles and preprocesses obs[t] and asks the controller for actions[t+1].

Alignment (one interval of action delay): at boundary t, actions[t] (chosen at t-1) is being flown; the
controller sees obs[t] and the two committed actions (actions[t-1], actions[t]) and returns actions[t+1], which
is flown in (t+1, t+2]. `fly_after` = 1 interval is the only value the loop implements; the recorder
writes actions[t] beside obs[t] (learner/onboard/episode.py), so the model's alignment is a training setting.

Link budget at 115200 baud (11.5 bytes per ms, 103 bytes per 9 ms tick each way): to the FC, SET_RAW_RC with
8 channels (22 B) + ATTITUDE (6 B) + RAW_IMU (6 B) + ANALOG (6 B) = 40 B; from it, the RC ack (6 B) + attitude
(12 B) + IMU (24 B) + analog (13 B) = 55 B. Both fit with room to spare; Betaflight answers one command per
serial task run, so its serial_update_rate_hz must be well above the 333 commands a second this sends.

Degraded data: a stream the configuration needs that comes up short is flagged stale in that step. After
`stale_hover_steps` stale steps in a row the controller is bypassed for a level, centre-throttle hover; after
`stale_disarm_s` the loop lands (throttle down) and disarms. A dead FC link (no reply for `fc_timeout_s`) ends
the flight with an error naming it: the FC's own failsafe then takes over, as on the real drone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from learner.onboard.clock import Clock
from learner.onboard.control import CommandShaper, ControlLimits
from learner.onboard.devices import Devices
from learner.onboard.drivers.mocap_receiver import MocapSample
from learner.onboard.drivers.msp_client import (
    MspClient,
    decode_analog_volts,
    decode_attitude,
    decode_raw_imu,
    decode_status_ex,
)
from learner.onboard.msp import commands as msp
from learner.onboard.preprocess import BackwardDifference, Preprocessor, yaw_of_one
from learner.onboard.slot import Controller, TrimConfig
from learner.onboard.streams import STREAMS, Measured, StepWindow, StreamBuffer, assemble, config_streams
from learner.onboard.tof_layout import read_layout
from learner.timing import SUB_ACTIONS, SUB_STEP_S

AUX_LOW, AUX_HIGH = 1000, 1900
THROTTLE_OFF_US = 1000
HOVER_HEIGHT_M = 1.0  # the goal is this far above the marker (the scenarios' hover_height_m)
BATTERY_EVERY = 44  # ticks: about 400 ms, the paper's battery stream
Goal = np.ndarray | Callable[[float], np.ndarray]  # the pose to hover at, or that pose by the seconds flown


@dataclass(frozen=True)
class LoopConfig:
    """[loop]: the onboard loop's settings."""

    config: str = "mocapvel"  # the drone configuration: which streams the model sees
    limits: ControlLimits = field(default_factory=ControlLimits)
    trim: TrimConfig = field(default_factory=TrimConfig)  # a learnt controller's goal trim
    fly_after: int = 1  # intervals between choosing an interval's actions and flying them (not the model's
    # data.action_delay, which says which recorded action drives a transition)
    tof: bool | None = None  # read the ToF ring; None: when the configuration uses the LiDAR
    arm_timeout_s: float = 10.0  # Betaflight refuses to arm for its 5 s boot grace time
    fc_timeout_s: float = 0.5
    stale_hover_steps: int = 3
    stale_disarm_s: float = 2.0
    velocity_lag: int = 4  # mocap samples the MocapVel velocity differences over (about 33 ms)

    def __post_init__(self) -> None:
        config_streams(self.config)
        if self.fly_after != 1:
            raise ValueError(f"loop fly_after={self.fly_after}: the onboard loop implements 1 interval")

    @property
    def uses_tof(self) -> bool:
        return "lidar" in config_streams(self.config) if self.tof is None else self.tof


@dataclass
class StepRecord:
    """What the loop saw and did at one 72 ms step boundary t."""

    t_s: float
    obs: np.ndarray
    actions: np.ndarray  # actions[t]: the 8 sub-actions flown in (t, t+1]
    goal: np.ndarray
    position: np.ndarray  # mocap pose at t (the cage-frame truth the reward uses)
    velocity: np.ndarray
    yaw: float
    stale: tuple[str, ...]
    safe_mode: str  # "" normal, "hover" controller bypassed, "land" landing (stale streams, or a controller fault)
    armed: bool


# A safe mode's sub-actions: "hover" levels the drone at mid throttle, "land" also cuts the throttle command.
SAFE_ACTIONS = {"hover": np.zeros((SUB_ACTIONS, 4)), "land": np.zeros((SUB_ACTIONS, 4))}
SAFE_ACTIONS["land"][:, 3] = -1.0


class FlightError(RuntimeError):
    """The onboard loop could not go on (a dead link, a refusal to arm); the message names the device."""


class StepAssembly:
    """The loop's stream side: each sample filed into its stream buffer (and the raw log) as it arrives, and at a
    step boundary the window assembled and preprocessed into obs[t]. The harness's figures feed it synthetic
    samples through the same methods."""

    def __init__(self, config: LoopConfig, directions: np.ndarray | None = None) -> None:
        self.config = config.config
        self.buffers = {name: StreamBuffer(spec) for name, spec in STREAMS.items()}
        self.raw: dict[str, list[np.ndarray]] = {name: [] for name in STREAMS} | {"rc": []}
        self.pre = Preprocessor(config.config, directions)
        self._velocity = BackwardDifference(lag=config.velocity_lag)

    def push(self, name: str, t: float, values) -> None:
        values = np.asarray(values, dtype=np.float64)
        self.buffers[name].push(t, values)
        row = np.empty(values.size + 1)
        row[0], row[1:] = t, values
        self.raw[name].append(row)

    def mocap(self, t: float, s: MocapSample) -> None:
        """A drone pose filed at `t` on the drone's clock (the tracker's is another machine's); its velocity
        from the tracker's capture times, which are exact between its frames."""
        self.push("mocap_pose", t, [*s.position_m, *s.quaternion])
        self.push("mocap_velocity", t, self._velocity(s.t_s, s.position_m))
        self.push("compass", t, [yaw_of_one(*s.quaternion)])

    def marker(self, t: float, s: MocapSample) -> None:
        self.push("goal", t, [*s.position_m, *s.quaternion])

    def observe(self, t: float) -> tuple[StepWindow, np.ndarray]:
        """The window (t - 72 ms, t] of the configuration's streams, and obs[t] preprocessed from it."""
        window = assemble(self.buffers, self.config, t)
        return window, self.pre(window)

    def measured(self) -> Measured | None:
        """The newest mocap pose and velocity filed, or None before the first."""
        pose, vel = self.buffers["mocap_pose"].latest(), self.buffers["mocap_velocity"].latest()
        if pose is None or vel is None:
            return None
        return Measured(pose[0], pose[1], vel[1])


class OnboardLoop:
    def __init__(self, devices: Devices, clock: Clock, config: LoopConfig, controller: Controller) -> None:
        self.devices = devices
        self.clock = clock
        self.config = config
        self.controller = controller
        self.msp = MspClient(devices.fc)
        self.layout = layout = read_layout(devices.tof_layout) if devices.tof_layout is not None else None
        directions = np.array([m.direction for m in layout.sensors]) if layout is not None else None
        self.streams = StepAssembly(config, directions)
        self.shaper = CommandShaper(config.limits)
        self.tof = None
        if config.uses_tof:
            from learner.onboard.drivers.vl53l1x import TofRingDriver

            if devices.i2c is None or layout is None:
                raise FlightError(f"configuration {config.config!r} needs the ToF ring, but no I2C bus was opened")
            r = devices.tof_ranging
            self.tof = TofRingDriver(devices.i2c, devices.xshut, layout, sleep=devices.sleep,
                                     distance_mode=r.distance_mode, timing_budget_ms=r.timing_budget_ms,
                                     period_ms=r.period_ms)  # fmt: skip
        self.armed = False
        self.arming_flags = 0
        self.controller_fault = ""  # why the last flight landed on a controller's non-finite actions, if it did
        self._last_reply_s = 0.0
        self._aux = AUX_LOW

    # -- device I/O ------------------------------------------------------------------------------------
    def drain(self) -> None:
        """File every MSP reply and mocap packet that has arrived into its stream."""
        now = self.clock.now()
        for f in self.msp.replies():
            self._last_reply_s = now
            if f.cmd == msp.MSP_ATTITUDE:
                a = decode_attitude(f.payload)
                self.streams.push("imu_attitude", now, [a.roll_deg, a.pitch_deg, a.yaw_deg])
            elif f.cmd == msp.MSP_RAW_IMU:
                self.streams.push("imu_acc", now, decode_raw_imu(f.payload).acc_g)
            elif f.cmd == msp.MSP_ANALOG:
                self.streams.push("battery", now, [decode_analog_volts(f.payload)])
            elif f.cmd == msp.MSP_STATUS_EX:
                status = decode_status_ex(f.payload)
                self.armed, self.arming_flags = status.armed, status.arming_disable_flags
        drone, marker = self.devices.mocap.poll()
        for s in drone:
            self.streams.mocap(now, s)
        for s in marker:
            self.streams.marker(now, s)

    def send(self, rc_aetr: list[int], tick: int, extra: tuple[int, ...] = ()) -> None:
        channels = [*rc_aetr, self._aux, AUX_HIGH, 1500, 1500]  # AUX1 arm, AUX2 angle mode
        self.streams.raw["rc"].append(np.array([self.clock.now(), *channels], dtype=np.float64))
        frames = [(msp.MSP_SET_RAW_RC, self.msp.raw_rc_payload(channels)), (msp.MSP_ATTITUDE, b""),
                  (msp.MSP_RAW_IMU, b"")]  # fmt: skip
        if tick % BATTERY_EVERY == 0:
            frames.append((msp.MSP_ANALOG, b""))
        frames += [(cmd, b"") for cmd in extra]
        self.msp.send_many(frames)

    def _tick_wait(self, t: float) -> None:
        self.clock.wait_until(t)
        self.drain()
        if t - self._last_reply_s > self.config.fc_timeout_s and self._last_reply_s > 0:
            raise FlightError(
                f"the flight controller stopped answering on its serial link at {self._last_reply_s:.2f} s"
            )

    # -- phases ----------------------------------------------------------------------------------------
    def boot(self) -> str:
        """Identify the FC and bring up the ToF ring. Returns the FC's identity."""
        ident = self.msp.identify(lambda dt: self.clock.wait_until(self.clock.now() + dt))
        self._last_reply_s = self.clock.now()
        if self.tof is not None:
            self.tof.boot()
            self.tof.start()
            # The ring's bring-up asks nothing of the FC (on the wall clock it takes about half a second; in
            # lockstep no loop time): the FC's silence counts from here.
            self._last_reply_s = self.clock.now()
        return ident

    def arm(self) -> None:
        """Hold the arm switch low with throttle off, then raise it until the FC reports armed."""
        t0 = self.clock.now()
        tick = 0
        self._aux = AUX_LOW
        while True:
            t = t0 + tick * SUB_STEP_S
            self._tick_wait(t)
            if self.armed:
                return
            # Betaflight wants to see the switch low before it will take a rising edge (ARMSWITCH flag).
            ready = t - t0 > 0.5 and self.arming_flags & ~(1 << 19) == 0
            self._aux = AUX_HIGH if ready else AUX_LOW
            self.send([1500, 1500, THROTTLE_OFF_US, 1500], tick, extra=(msp.MSP_STATUS_EX,))
            tick += 1
            if t - t0 > self.config.arm_timeout_s:
                names = msp.arming_disable_flag_names(self.arming_flags)
                raise FlightError(f"the flight controller refused to arm within {self.config.arm_timeout_s} s: {names}")

    def disarm(self, ticks: int = 20) -> None:
        self._aux = AUX_LOW
        t0 = self.clock.now()
        for tick in range(ticks):
            self._tick_wait(t0 + tick * SUB_STEP_S)
            self.send([1500, 1500, THROTTLE_OFF_US, 1500], tick, extra=(msp.MSP_STATUS_EX,))

    def _truth(self) -> tuple[np.ndarray, np.ndarray, float]:
        pose = self.streams.buffers["mocap_pose"].latest()
        vel = self.streams.buffers["mocap_velocity"].latest()
        if pose is None:
            return np.full(3, np.nan), np.full(3, np.nan), float("nan")
        return pose[1][:3].copy(), (vel[1].copy() if vel else np.zeros(3)), yaw_of_one(*pose[1][3:].tolist())

    def fly(
        self, seconds: float, goal: Goal, on_step: Callable[[StepRecord, StepWindow], bool | None] | None = None
    ) -> list[StepRecord]:
        """Fly the controller for `seconds` (armed already) towards `goal` (7,), the pose to hover at: on the
        drone, the goal marker's position raised by the hover height; or a function of the seconds flown that
        gives the goal at each step, as when the marker is moved during a flight. Returns one record per 72 ms
        step; `on_step` sees each and may return True to end the flight there."""
        goal_at = goal if callable(goal) else lambda _: goal
        self.streams.pre.reset()
        self.shaper.reset()
        self.controller.reset(goal_at(0.0))
        records: list[StepRecord] = []
        zeros = np.zeros((SUB_ACTIONS, 4))
        flying, chosen, previous = zeros, zeros, zeros
        stale_run, stale_since = 0, None
        safe_mode = ""
        self.controller_fault = ""
        t0 = self.clock.now()
        n_ticks = round(seconds / SUB_STEP_S)
        for tick in range(n_ticks + 1):
            t = t0 + tick * SUB_STEP_S
            self._tick_wait(t)
            if tick % SUB_ACTIONS == 0:
                # On the wall clock, a step whose work ran past a tick leaves the loop late: the interval starts
                # now instead, so the lag cannot build up step after step (in lockstep the loop is never late).
                late = self.clock.now() - t
                if late >= SUB_STEP_S:
                    t0, t = t0 + late, t + late
                goal = np.asarray(goal_at(t - t0))
                if self.tof is not None:
                    self.streams.push("lidar", t, self.tof.poll().ranges_m)
                window, obs = self.streams.observe(t)
                needed_stale = [s for s in window.stale if s != "battery"]
                stale_run = stale_run + 1 if needed_stale else 0
                stale_since = (stale_since or t) if needed_stale else None
                previous, flying = flying, chosen
                if self.controller_fault or (stale_since is not None and t - stale_since >= self.config.stale_disarm_s):
                    safe_mode = "land"
                elif stale_run >= self.config.stale_hover_steps:
                    safe_mode = "hover"
                else:
                    safe_mode = ""
                if safe_mode:
                    chosen = SAFE_ACTIONS[safe_mode].copy()
                else:
                    committed = np.stack([previous, flying])
                    chosen = np.asarray(self.controller.act(obs, committed, goal, self.streams.measured()), np.float64)
                    if chosen.shape != (SUB_ACTIONS, 4):
                        raise FlightError(f"the controller returned actions of shape {chosen.shape} at {t:.3f} s; "
                                          "expected (8, 4)")  # fmt: skip
                    if not np.all(np.isfinite(chosen)):
                        # A filter that diverged stays diverged: land for the rest of the flight, and say so.
                        self.controller_fault = f"the controller returned NaN or inf actions at {t:.3f} s"
                        safe_mode, chosen = "land", SAFE_ACTIONS["land"].copy()
                    chosen = np.clip(chosen, -1.0, 1.0)
                position, velocity, yaw = self._truth()
                rec = StepRecord(t, obs, flying.copy(), np.asarray(goal, dtype=np.float64), position, velocity, yaw,
                                 window.stale, safe_mode, self.armed)  # fmt: skip
                if tick < n_ticks:
                    records.append(rec)
                if on_step is not None and on_step(rec, window):
                    break
                if safe_mode == "land" and position[2] < 0.15:
                    break
            if tick == n_ticks:
                break
            _, rc = self.shaper(flying[tick % SUB_ACTIONS])
            self.send(rc, tick, extra=(msp.MSP_STATUS_EX,) if tick % SUB_ACTIONS == 4 else ())
        return records

    def mission(
        self, seconds: float, goal: Goal, on_step: Callable | None = None, land: bool = True
    ) -> tuple[str, list[StepRecord]]:
        """Boot, arm, fly the controller for `seconds`, then land where it is under PID and disarm."""
        from learner.onboard.pid import PidController

        identity = self.boot()
        self.arm()
        records = self.fly(seconds, goal, on_step=on_step)
        if land:
            flier, fault = self.controller, self.controller_fault  # the controller's flight's, not the landing's
            lander = PidController(limits=self.config.limits)
            lander.land(self.streams.measured())
            self.controller = lander
            self.fly(3.0, goal)
            self.disarm()
            self.controller, self.controller_fault = flier, fault
        return identity, records
