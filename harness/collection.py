"""Recording flights for training (the paper's "Data Collection"): episodes of one controller from random floor
starts towards random goals, one Episode file each (learner/onboard/episode.py). A collection resumes: episodes
already in the folder's index are kept and not flown again.

The PID explorer chases its own random targets. A learnt controller is given its goals: one an episode, or
with `goal_seconds` a new one every few seconds (GoalSchedule), as someone moving the marker would. Goals that
move put more of the data near the corners and heights the scenarios fly to (docs/experiments/moving-goals.md).
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness.flight import fly, random_floor_start
from harness.processes import in_processes
from harness.randomisation import RandomisationConfig, draw, nominal_inertia
from harness.scenarios import MARKER_HEIGHTS_M
from learner.onboard.control import ControlLimits
from learner.onboard.devices import DeviceConfig
from learner.onboard.episode import Episode, read_index, save_episode
from learner.onboard.loop import HOVER_HEIGHT_M, LoopConfig
from learner.onboard.recorder import episode_from_flight
from learner.timing import STEP_S


@dataclass
class CollectionSummary:
    written: int
    indexed: int
    steps: int
    mean_reward: float
    degraded: int
    wall_s: float


GOAL_XY_M = 1.2  # a random goal lies within this of the cage's centre in x and y


@dataclass(frozen=True)
class GoalSchedule:
    """Goals that change during a flight (learner.onboard.loop's Goal, a function of the seconds flown): the drone
    then flies between goals from the air as well as lifting off to the first, and hovers at more of them. A
    goal is at one of the scenarios' hover heights, above a marker on the floor or on the box, and faces the
    scenarios' fixed goal yaw, 0: the scenarios fly only that yaw, and random goal yaws would be data for
    another task (docs/experiments/moving-goals.md)."""

    change_s: np.ndarray  # (K,) when each goal begins; the first at 0
    goals: np.ndarray  # (K, 7)

    @classmethod
    def draw(cls, rng: np.random.Generator, seconds: float, mean_hold_s: float) -> GoalSchedule:
        """Holds uniform within half `mean_hold_s` of it, until `seconds` are covered."""
        change = [0.0]
        while change[-1] < seconds:
            change.append(change[-1] + rng.uniform(0.5, 1.5) * mean_hold_s)
        n = len(change) - 1
        xy = rng.uniform(-GOAL_XY_M, GOAL_XY_M, (n, 2))
        z = HOVER_HEIGHT_M + rng.choice(MARKER_HEIGHTS_M, n)
        return cls(np.array(change[:-1]), np.column_stack([xy, z, np.ones(n), np.zeros((n, 3))]))

    def __call__(self, t_s: float) -> np.ndarray:
        return self.goals[np.searchsorted(self.change_s, t_s, side="right") - 1]


@dataclass(frozen=True)
class EpisodeJob:
    """Everything one episode's flight depends on: it flies the same wherever and whenever it runs."""

    name: str
    index: int
    config: str
    controller: str
    seed: int
    prefix: str
    episode_seconds: float
    yaw_enabled: bool
    randomisation: RandomisationConfig | None
    goal_seconds: float = 0.0  # a learnt controller's mean hold per goal (GoalSchedule); 0: one goal
    devices: DeviceConfig | None = None  # the endpoints that are real; None: all emulated
    sample: bool = False  # a learnt controller samples u ~ pi, seeded by the episode
    record_dir: str | None = None  # a rerun recording of the episode into this folder (harness/recording.py)


def fly_episode(job: EpisodeJob, on_step: Callable | None = None) -> Episode:
    """One recorded episode: a random floor start, a random goal and an airframe drawn from the job's seed."""
    rng = np.random.default_rng([job.seed, zlib.crc32(job.prefix.encode()), job.index])
    start = random_floor_start(rng, job.yaw_enabled)
    goal = np.array([*rng.uniform(-GOAL_XY_M, GOAL_XY_M, 2), HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
    flight_seed = int(rng.integers(2**31))
    if job.goal_seconds > 0 and job.controller != "explore":
        # A generator of its own, so that the episode's start, airframe and flight seed are those it had
        # with one goal.
        schedule_rng = np.random.default_rng([job.seed, zlib.crc32(job.prefix.encode()), job.index, 1])
        goal = GoalSchedule.draw(schedule_rng, job.episode_seconds, job.goal_seconds)
    overrides = draw(job.randomisation, flight_seed, nominal_inertia()) if job.randomisation else None
    loop_config = LoopConfig(config=job.config, limits=ControlLimits(yaw_enabled=job.yaw_enabled))
    hooks = {"on_step": on_step}
    if job.record_dir is not None:
        from harness.recording import FlightRecording

        recording = FlightRecording(job.name)
        hooks = recording.hooks(on_step)
    flight = fly(job.controller, loop_config, start, goal, job.episode_seconds, seed=flight_seed,
                 overrides=overrides, devices=job.devices, sample=job.sample, **hooks)  # fmt: skip
    if job.record_dir is not None:
        recording.save(Path(job.record_dir) / f"{job.name}.rrd")
    meta = {"controller": job.controller, "fc": flight.fc_identity, "episode": job.index}
    if overrides is not None:
        meta["overrides"] = {k: v for k, v in asdict(overrides).items() if v is not None}
    return episode_from_flight(job.name, flight.loop, flight.records, job.seed, job.yaw_enabled, meta)


def collect(
    out,
    config: str,
    minutes: float,
    controller: str = "explore",
    seed: int = 0,
    episode_seconds: float = 60.0,
    yaw_enabled: bool = False,
    prefix: str | None = None,
    randomisation: RandomisationConfig | None = None,
    workers: int = 1,
    goal_seconds: float = 0.0,
    devices: DeviceConfig | None = None,
    sample: bool = False,
    record_dir: str | Path | None = None,
    address: str | None = None,
) -> CollectionSummary:
    """Fly and record `minutes` of `controller` into folder `out`; episode names are `<prefix>-e0000`....
    With `randomisation`, each episode's airframe is drawn from its ranges (recorded in the episode's meta).
    With `goal_seconds`, a controller other than the explorer gets a new goal about that often (GoalSchedule).
    With `workers` > 1 the episodes fly in that many processes, and come out the same as in one; this process
    writes each one as it lands, so an interruption loses only the episodes in flight. `devices`: a device file's
    config, which endpoints are real. `sample`: a learnt controller samples its actions (the paper's u ~ pi).
    `record_dir`: each episode flown also leaves a rerun recording there, `<name>.rrd` (harness/recording.py).
    `address`: the episodes fly as Ray tasks of that cluster instead (harness/processes.py), with the same data."""
    if not (math.isfinite(minutes) and 0 < minutes <= 600):
        raise ValueError(f"minutes={minutes!r} must be in (0, 600]")
    if not 5 <= episode_seconds <= 600:
        raise ValueError(f"episode_seconds={episode_seconds!r} must be in [5, 600]")
    if workers < 1:
        raise ValueError(f"workers={workers!r} must be at least 1")
    if not (goal_seconds == 0 or 1 <= goal_seconds <= episode_seconds):
        raise ValueError(f"goal_seconds={goal_seconds!r} must be 0 (one goal) or in [1, episode_seconds]")
    prefix = prefix or f"{config}-s{seed}"
    LoopConfig(config=config)  # an unknown configuration fails here, before any flight
    n_episodes = math.ceil(minutes * 60 / episode_seconds)
    existing = read_index(out)
    others = sorted({e["config"] for e in existing.values()} - {config})
    if others:
        raise ValueError(f"{out} holds episodes of configuration(s) {others}; a folder holds one configuration, "
                         f"so {config!r} needs another folder")  # fmt: skip
    t0 = time.perf_counter()
    written, steps, degraded = 0, 0, 0
    rewards: dict[str, float] = {}
    steps_per_episode = round(episode_seconds / STEP_S)
    bar = tqdm(total=n_episodes * steps_per_episode, desc=f"collect {prefix}", unit="step")
    jobs = []
    for i in range(n_episodes):
        name = f"{prefix}-e{i:04d}"
        if name in existing:
            bar.update(steps_per_episode)
        else:
            jobs.append(EpisodeJob(name, i, config, controller, seed, prefix, episode_seconds, yaw_enabled,
                                   randomisation, goal_seconds, devices, sample,
                                   None if record_dir is None else str(record_dir)))  # fmt: skip

    def progress(record, window) -> None:  # returning nothing: the flight goes on
        bar.update(1)

    def landed(ep: Episode) -> None:
        nonlocal written, steps, degraded
        save_episode(ep, out)
        written += 1
        steps += len(ep)
        rewards[ep.name] = float(ep.reward.mean())
        degraded += ep.meta["safe_mode_steps"] > 0
        if ep.meta["controller_fault"]:
            tqdm.write(f"{ep.name}: {ep.meta['controller_fault']}; it landed there, and the episode is kept")

    if address is None and (workers == 1 or len(jobs) <= 1):
        for job in jobs:
            landed(fly_episode(job, progress))
    else:
        try:
            for _, ep in in_processes(fly_episode, jobs, workers, address):
                landed(ep)
                bar.update(steps_per_episode)
        except ChildProcessError as e:
            raise ChildProcessError(
                f"{e}; the {written} episode(s) that landed are in {out}, and running the "
                "collection again flies the rest"
            ) from e
    bar.close()
    mean_reward = float(np.mean([rewards[k] for k in sorted(rewards)])) if rewards else math.nan  # in name order
    return CollectionSummary(written, len(read_index(out)), steps, mean_reward, degraded, time.perf_counter() - t0)
