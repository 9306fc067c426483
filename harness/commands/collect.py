"""`flyhil collect`: fly the PID exploration controller and record episodes for training (the paper's
"Data Collection")."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness.flight import fly, random_floor_start
from learner.control import ControlLimits
from learner.episode import read_index, save_episode
from learner.loop import LoopConfig
from learner.onboard import HOVER_HEIGHT_M
from learner.recorder import episode_from_flight
from learner.streams import CONFIGS, STEP_S


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="record PID exploration flights", description=__doc__)
    p.add_argument("--minutes", type=float, default=1.0, help="flight time to record (default 1)")
    p.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel", help="drone configuration")
    p.add_argument("--out", type=Path, required=True, help="data folder (episodes + index.json)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-seconds", type=float, default=60.0, help="length of one episode (default 60)")
    p.add_argument("--yaw", choices=("off", "on"), default="off", help="yaw actuation (default off)")
    p.add_argument("--controller", default="explore", help="'explore' (PID), 'pid' or a checkpoint")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.minutes) and 0 < args.minutes <= 600):
        raise ValueError(f"--minutes {args.minutes!r} must be in (0, 600]")
    if not 5 <= args.episode_seconds <= 600:
        raise ValueError(f"--episode-seconds {args.episode_seconds!r} must be in [5, 600]")
    yaw_enabled = args.yaw == "on"
    loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=yaw_enabled))
    n_episodes = math.ceil(args.minutes * 60 / args.episode_seconds)
    existing = read_index(args.out)
    t0 = time.perf_counter()
    written, steps, rewards, unsafe = 0, 0, [], 0
    bar = tqdm(total=round(n_episodes * args.episode_seconds / STEP_S), desc=f"collect {args.config}", unit="step")

    def progress(record, window) -> None:  # returning nothing: the flight goes on
        bar.update(1)

    for i in range(n_episodes):
        name = f"{args.config}-s{args.seed}-e{i:04d}"
        if name in existing:  # a resumed collection keeps what it already has
            bar.update(round(args.episode_seconds / STEP_S))
            continue
        rng = np.random.default_rng([args.seed, i])
        start = random_floor_start(rng, yaw_enabled)
        goal = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0])
        flight = fly(args.controller, loop_config, start, goal, args.episode_seconds, seed=int(rng.integers(2**31)),
                     on_step=progress)  # fmt: skip
        ep = episode_from_flight(name, flight.loop, flight.records, args.seed, yaw_enabled,
                                 {"controller": args.controller, "fc": flight.fc_identity, "episode": i})  # fmt: skip
        save_episode(ep, args.out)
        written += 1
        steps += len(ep)
        rewards.append(float(ep.reward.mean()))
        unsafe += ep.meta["safe_mode_steps"] > 0
    bar.close()
    wall = time.perf_counter() - t0
    flown = steps * STEP_S
    print(f"episodes written   {written} to {args.out} ({len(read_index(args.out))} in its index)")
    print(f"flight recorded    {flown / 60:.2f} min, {steps} steps of 72 ms")
    if rewards:
        print(f"mean reward        {np.mean(rewards):.3f} per step")
    print(f"degraded episodes  {unsafe} (stale streams forced a hover or landing)")
    print(f"wall time          {wall:.1f} s: {flown / max(wall, 1e-9):.1f} x real time")
    return 0
