"""Recording flights for training (the paper's "Data Collection"): episodes of one controller from random floor
starts towards random goals, one Episode file each (learner/episode.py). A collection resumes: episodes
already in the folder's index are kept and not flown again.
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from harness.flight import fly, random_floor_start
from harness.randomisation import RandomisationConfig, draw, nominal_inertia
from learner.control import ControlLimits
from learner.episode import read_index, save_episode
from learner.loop import LoopConfig
from learner.onboard import HOVER_HEIGHT_M
from learner.recorder import episode_from_flight
from learner.streams import STEP_S


@dataclass
class CollectionSummary:
    written: int
    indexed: int
    steps: int
    mean_reward: float
    degraded: int
    wall_s: float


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
) -> CollectionSummary:
    """Fly and record `minutes` of `controller` into folder `out`; episode names are `<prefix>-e0000`....
    With `randomisation`, each episode's airframe is drawn from its ranges (recorded in the episode's meta)."""
    if not (math.isfinite(minutes) and 0 < minutes <= 600):
        raise ValueError(f"minutes={minutes!r} must be in (0, 600]")
    if not 5 <= episode_seconds <= 600:
        raise ValueError(f"episode_seconds={episode_seconds!r} must be in [5, 600]")
    prefix = prefix or f"{config}-s{seed}"
    loop_config = LoopConfig(config=config, limits=ControlLimits(yaw_enabled=yaw_enabled))
    n_episodes = math.ceil(minutes * 60 / episode_seconds)
    existing = read_index(out)
    others = sorted({e["config"] for e in existing.values()} - {config})
    if others:
        raise ValueError(f"{out} holds episodes of configuration(s) {others}; a folder holds one configuration, "
                         f"so {config!r} needs another folder")  # fmt: skip
    t0 = time.perf_counter()
    written, steps, rewards, degraded = 0, 0, [], 0
    bar = tqdm(total=round(n_episodes * episode_seconds / STEP_S), desc=f"collect {prefix}", unit="step")

    def progress(record, window) -> None:  # returning nothing: the flight goes on
        bar.update(1)

    for i in range(n_episodes):
        name = f"{prefix}-e{i:04d}"
        if name in existing:
            bar.update(round(episode_seconds / STEP_S))
            continue
        rng = np.random.default_rng([seed, zlib.crc32(prefix.encode()), i])
        start = random_floor_start(rng, yaw_enabled)
        goal = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
        flight_seed = int(rng.integers(2**31))
        overrides = draw(randomisation, flight_seed, nominal_inertia()) if randomisation else None
        flight = fly(controller, loop_config, start, goal, episode_seconds, seed=flight_seed, on_step=progress,
                     overrides=overrides)  # fmt: skip
        meta = {"controller": controller, "fc": flight.fc_identity, "episode": i}
        if overrides is not None:
            meta["overrides"] = {k: v for k, v in asdict(overrides).items() if v is not None}
        ep = episode_from_flight(name, flight.loop, flight.records, seed, yaw_enabled, meta)
        save_episode(ep, out)
        written += 1
        steps += len(ep)
        rewards.append(float(ep.reward.mean()))
        degraded += ep.meta["safe_mode_steps"] > 0
    bar.close()
    return CollectionSummary(written, len(read_index(out)), steps, float(np.mean(rewards)) if rewards else math.nan,
                             degraded, time.perf_counter() - t0)  # fmt: skip
