"""The scenario runner: every start/goal pair of a scenario file, flown by a controller in every requested drone
configuration and setting, K times each, in parallel over local processes or Ray tasks; deterministic per seed.

Each flight is judged on the sim's ground truth every 72 ms (harness/metrics.py) and ends once its verdict is
known: the success window and the second after it, or the time limit. A controller that raises or returns
NaN fails its flight with the reason; the run goes on. Each flight also leaves a rerun recording.
"""

from __future__ import annotations

import math
import traceback
import zlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from harness.flight import fly
from harness.metrics import errors, judge
from harness.processes import in_processes
from harness.randomisation import draw, load_randomisation, nominal_inertia
from harness.recording import FlightRecording
from harness.scenarios import Pair, Rules, Scenario, Setting, load_scenario
from harness.sim import Start
from learner.onboard.control import ControlLimits
from learner.onboard.devices import load_device_config
from learner.onboard.loop import LoopConfig
from learner.onboard.slot import TrimConfig

FAILSAFE_S = 1.5  # after the onboard loop gives up, long enough for Betaflight's failsafe to disarm


@dataclass(frozen=True)
class Job:
    scenario: str
    setting: str
    pair: int
    repeat: int
    config: str
    controller: str
    seed: int
    time_limit_s: float
    record_dir: str | None = None
    fault_case: int = -1  # index into the scenario's fault_cases; -1 flies without faults
    randomise: str | None = None  # a domain-randomisation TOML: the airframe is drawn per flight from the seed
    trim: str = "auto"  # a learnt controller's goal trim source (learner.onboard.controller.TrimConfig)
    relative_position: str = "auto"  # and where its relative goal takes the position from (the same)
    devices: str | None = None  # a device file naming real endpoints; None: all emulated
    realtime: bool = False  # the onboard program in its own process on the wall clock (harness/realtime.py)


@dataclass
class FlightResult:
    setting: str
    config: str
    controller: str
    pair: int
    repeat: int
    seed: int
    fault: str = ""  # the fault case's label; "" fault-free
    level: float = math.nan  # the fault case's swept severity or duration
    success: bool = False
    time_to_success_s: float = math.nan
    final_position_error_cm: float = math.nan
    final_yaw_error_deg: float = math.nan
    hit_wall: bool = False
    disarmed: bool = False
    error: str = ""
    recording: str = ""
    t_s: list[float] = field(default_factory=list)
    position_error_m: list[float] = field(default_factory=list)
    yaw_error_deg: list[float] = field(default_factory=list)
    timing: dict = field(default_factory=dict)  # a real-time flight's wall-clock figures (the onboard summary's)

    def row(self) -> dict:
        """The CSV row: everything but the time series (and a real-time flight's timing)."""
        d = asdict(self)
        for key in ("t_s", "position_error_m", "yaw_error_deg", "timing"):
            d.pop(key)
        return d


def job_seed(base: int, setting: str, pair: int, repeat: int) -> int:
    """Independent of the configuration and controller, so every row flies the same starts and noise."""
    return zlib.crc32(f"{base}/{setting}/{pair}/{repeat}".encode())


def start_yaw_rad(pair: Pair, seed: int) -> float:
    """The pair's start yaw where the file gives it; else (yaw active) drawn from the flight's seed."""
    if pair.start_yaw_deg is not None:
        return math.radians(pair.start_yaw_deg)
    return float(np.random.default_rng(seed).uniform(-math.pi, math.pi))


class Planned(NamedTuple):
    """What a job flies, from its scenario file."""

    scenario: Scenario
    setting: Setting
    pair: Pair
    rules: Rules
    start_yaw: float
    goal_position: tuple
    goal_yaw: float
    goal: np.ndarray  # (7,) the pose to hover at
    loop_config: LoopConfig


def _planned(job: Job) -> Planned:
    scenario = load_scenario(job.scenario)
    setting = scenario.settings[job.setting]
    pair = setting.pairs[job.pair]
    rules = replace(scenario.rules, time_limit_s=job.time_limit_s)
    goal_position, goal_yaw = scenario.goal(setting, pair)
    goal = np.array([*goal_position, math.cos(goal_yaw / 2), 0.0, 0.0, math.sin(goal_yaw / 2)])
    loop_config = LoopConfig(config=job.config, limits=ControlLimits(yaw_enabled=setting.yaw),
                             trim=TrimConfig(source=job.trim, relative_position=job.relative_position))  # fmt: skip
    return Planned(scenario, setting, pair, rules, start_yaw_rad(pair, job.seed), goal_position, goal_yaw, goal,
                   loop_config)  # fmt: skip


def _judged(result: FlightResult, truth: list, goal_position, goal_yaw: float, rules: Rules, yaw_on: bool) -> None:
    """The flight's verdict and error series into `result`, from its truth: (t, position, yaw, wall force) a step."""
    t = np.array([x[0] for x in truth])
    pos, yaw = np.array([x[1] for x in truth]), np.array([x[2] for x in truth])
    outcome = judge(t, pos, yaw, goal_position, goal_yaw, rules, yaw_on)
    pos_err, yaw_err = errors(pos, yaw, np.array(goal_position), goal_yaw)
    result.success = outcome.success and not result.error
    result.time_to_success_s = outcome.time_to_success_s
    result.final_position_error_cm = outcome.final_position_error_cm
    result.final_yaw_error_deg = outcome.final_yaw_error_deg
    result.hit_wall = bool(max(x[3] for x in truth) > 1.0)
    result.t_s, result.position_error_m = t.tolist(), pos_err.tolist()
    result.yaw_error_deg = np.degrees(yaw_err).tolist()


def run_job(job: Job) -> FlightResult:
    if job.realtime:
        return run_job_realtime(job)
    scenario, setting, pair, rules, start_yaw, goal_position, goal_yaw, goal, loop_config = _planned(job)
    case = scenario.fault_cases[job.fault_case] if job.fault_case >= 0 else None
    result = FlightResult(job.setting, job.config, job.controller, pair.index, job.repeat, job.seed)
    if case is not None:
        result.fault, result.level = case.label, case.level
    truth: list[tuple[float, tuple, float, float]] = []
    name = f"{job.setting}-{job.config}-pair{pair.index}-r{job.repeat}" + (
        f"-{Path(job.scenario).stem}{job.fault_case}" if case is not None else "")  # fmt: skip
    faults = case.faults if case else ()
    radius = rules.success_radius_m
    recording = FlightRecording(name, success_radius_m=radius, faults=faults) if job.record_dir else None
    state = {"world": None, "t0": None}

    def on_world(world) -> None:
        state["world"] = world
        if recording is not None:
            recording.attach_world(world)

    def on_step(record, window) -> bool:
        world = state["world"]
        s = world.sim.state()
        t0 = state["t0"] = record.t_s if state["t0"] is None else state["t0"]
        truth.append((record.t_s - t0, s.position_m, s.rpy_rad[2], s.wall_force_n))
        if recording is not None:
            recording.log_step(record.t_s - t0, record, window, s)
        t = np.array([x[0] for x in truth])
        outcome = judge(t, np.array([x[1] for x in truth]), np.array([x[2] for x in truth]), goal_position, goal_yaw,
                        rules, setting.yaw)  # fmt: skip
        return outcome.success and outcome.done_at_s <= t[-1] + 1e-9

    overrides = draw(load_randomisation(job.randomise), job.seed, nominal_inertia()) if job.randomise else None
    try:
        start = Start(position_m=(*pair.start, None), rpy_rad=(0.0, 0.0, start_yaw))
        flight = fly(job.controller, loop_config, start, goal, rules.time_limit_s, job.seed, on_step=on_step,
                     land=False, marker=pair.marker, on_world=on_world, faults=faults, failsafe_s=FAILSAFE_S,
                     overrides=overrides, on_loop=recording.attach_loop if recording is not None else None,
                     devices=load_device_config(job.devices) if job.devices else None)  # fmt: skip
        result.error = flight.loop.controller_fault  # it landed on the controller's non-finite actions
    except Exception as e:  # a controller that raises fails its own flight, never the run
        result.error = f"{type(e).__name__}: {e}".splitlines()[0][:300]
        if not isinstance(e, (ValueError, RuntimeError, FloatingPointError)):  # a bug: say where
            where = traceback.extract_tb(e.__traceback__)[-1]
            result.error += f" (at {Path(where.filename).name}:{where.lineno} in {where.name})"
    if truth:
        _judged(result, truth, goal_position, goal_yaw, rules, setting.yaw)
    world = state["world"]
    if world is not None:
        result.disarmed = not world.board.fc.armed
    if recording is not None:
        path = Path(job.record_dir) / f"{name}.rrd"
        recording.save(path)
        result.recording = str(path)
    return result


def run_job_realtime(job: Job) -> FlightResult:
    """`run_job` with the onboard program in its own process on the wall clock (harness/realtime.py): the same
    flight, judged the same way on the sim's truth every 72 ms, ended once its verdict is known. No rerun
    recording (the loop's records stay in the onboard process); fault cases need the in-process injector."""
    from harness.realtime import fly_realtime

    if job.fault_case >= 0:
        raise ValueError("--realtime flies fault-free scenarios only (fault injection wraps the in-process loop)")
    _, setting, pair, rules, start_yaw, goal_position, goal_yaw, goal, loop_config = _planned(job)
    result = FlightResult(job.setting, job.config, job.controller, pair.index, job.repeat, job.seed)

    def arrays(truth):
        return np.array([x[0] for x in truth]), np.array([x[1] for x in truth]), np.array([x[2] for x in truth])

    def stop(truth) -> bool:
        t, pos, yaw = arrays(truth)
        outcome = judge(t, pos, yaw, goal_position, goal_yaw, rules, setting.yaw)
        return outcome.success and outcome.done_at_s <= t[-1] + 1e-9

    overrides = draw(load_randomisation(job.randomise), job.seed, nominal_inertia()) if job.randomise else None
    start = Start(position_m=(*pair.start, None), rpy_rad=(0.0, 0.0, start_yaw))
    flight = fly_realtime(job.controller, loop_config, start, goal, rules.time_limit_s, job.seed, marker=pair.marker,
                          overrides=overrides, land=False, stop=stop, failsafe_s=FAILSAFE_S)  # fmt: skip
    summary = flight.summary
    if not summary.get("ok") or summary.get("controller_fault"):
        why = summary.get("error") or summary.get("controller_fault")
        result.error = f"onboard process: {why}".splitlines()[0][:300]
    result.timing = {"timing": summary.get("timing", {}), "samples": summary.get("timing_samples", {}),
                     "world_lag_s": flight.world_lag_s, "i2c": flight.i2c,
                     "tof_faults": len(summary.get("tof_faults", []))}  # fmt: skip
    truth = flight.truth
    if truth:
        _judged(result, truth, goal_position, goal_yaw, rules, setting.yaw)
    # As in lockstep: the FC's arming when the flight ends, or after the failsafe time where the loop gave up.
    result.disarmed = not (flight.world.board.fc.armed if result.error else flight.armed_at_end)
    return result


def plan(sc: Scenario, settings: list[str], configs: list[str], controller: str, repeat: int, seed: int,
         record_dir: str | None, fault_cases: list[int] | None = None) -> list[Job]:  # fmt: skip
    """Every flight; `fault_cases` (indexes into sc.fault_cases, -1 fault-free) by default the file's own."""
    cases = fault_cases if fault_cases is not None else (list(range(len(sc.fault_cases))) or [-1])
    unknown = [s for s in settings if s not in sc.settings]
    if unknown:
        raise ValueError(f"{sc.path}: no setting(s) {unknown}; it has {sorted(sc.settings)}")
    return [
        Job(
            str(sc.path),
            s,
            p.index,
            r,
            c,
            controller,
            job_seed(seed, s, p.index, r),
            sc.rules.time_limit_s,
            record_dir,
            k,
        )
        for k in cases
        for s in settings
        for c in configs
        for p in sc.settings[s].pairs
        for r in range(repeat)
    ]


def run_all(jobs: list[Job], workers: int, address: str | None = None) -> list[FlightResult]:
    """Flies the jobs over `workers` processes (1: in this process), or with `address` as Ray tasks of that
    cluster (harness/processes.py), with a progress bar; results in job order."""
    results: list[FlightResult | None] = [None] * len(jobs)
    with tqdm(total=len(jobs), desc="flights", unit="flight") as bar:
        if workers <= 1 and address is None:
            for i, job in enumerate(jobs):
                results[i] = run_job(job)
                bar.update(1)
        else:
            for i, res in in_processes(run_job, jobs, workers, address):
                results[i] = res
                bar.update(1)
    return results
