"""cProfile of the hot paths at the mocapvel preset's sizes, one thread (docs/experiments/speed.md).

    python benchmarks/profile_hot_paths.py
        [model|model_matmuls|controller|onboard|loop|loop_lidar|loop_split|loop_lidar_split|tof] [--top 25]

model:      model updates (model_loss, backward, clip, Adam) at batch 64, windows of 40
controller: actor + critic updates (filter pass for the starts, 25 imagined steps, both optimisers), batch 128
onboard:    the LearntController's filter + policy step at batch 1
tof:        the ToF position fix of a hovering drone
model_matmuls: no cProfile; torch.profiler's matrix products of a model update, each with its rate in GFLOP/s
loop:       the lockstep loop (sim, FC, devices, drivers, streams, PID) for 10 s of airborne flight, MocapVel
loop_lidar: the same, LiDARVel
loop_split, loop_lidar_split: no profiler; the loop's thread CPU time per simulated second, beside the FC board and
            the world stepping alone in the same process, and the loop's parts

Prints the top entries by own time (tottime) and by cumulative time, each with its share of the total.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))


def workload(name: str):
    """(setup-free callable, repeats)."""
    torch.set_num_threads(1)
    if name in ("model", "controller", "onboard"):
        from bench_learner import agent_updater, model_updater, setup

        s = setup()
    if name == "model":
        return model_updater(s), 10
    if name == "controller":
        agent_step = agent_updater(s)
        return (lambda: agent_step(s.cfg.agent.horizon)), 10
    if name == "onboard":
        from learner.onboard.controller import LearntController

        ctrl = LearntController(s.model.filter, s.policy, s.cfg.data, s.eps[0].obs_slices, readout=s.model.reward)
        ep, committed = s.eps[0], np.zeros((2, 8, 4), np.float32)
        for t in range(10):
            ctrl.act(ep.obs[t], committed, ep.goal[t])
        state = {"t": 10}

        def step():
            for _ in range(200):
                t = state["t"] = (state["t"] + 1) % 390 + 5
                ctrl.act(ep.obs[t], committed, ep.goal[t])

        return step, 5
    if name == "tof":
        from bench_learner import tof_fix_ms

        return (lambda: tof_fix_ms(200)), 3
    if name in ("loop", "loop_lidar"):
        from bench_loop import LoopFlight

        config = "mocapvel" if name == "loop" else "lidarvel"
        flight = LoopFlight(config)  # booted, armed and airborne: the profile is of the flight alone
        return (lambda: print(f"{config} realtime factor under the profiler {flight.fly(5.0)[0]:.1f}")), 2
    raise SystemExit(f"unknown path {name!r}")


def loop_split(config: str, rounds: int = 5) -> None:
    """Where the loop's thread CPU time goes per simulated second, without a profiler (which inflates the many
    small calls): the airborne loop flying 1 s, alternating in the same process with the FC board stepping alone
    and the world (board and mocap) stepping alone for 0.2 s each (under the onboard loop's 0.5 s FC timeout);
    then the loop's parts timed per tick (about 111 calls a second each)."""
    import statistics
    import time
    from collections import Counter

    from bench_loop import GOAL, LoopFlight

    flight = LoopFlight(config)
    loop, world = flight.loop, flight.world

    def cpu_ms(fn, simulated_s: float) -> float:
        t0 = time.thread_time()
        fn()
        return 1e3 * (time.thread_time() - t0) / simulated_s

    def board_alone() -> None:
        for _ in range(400):
            world.board.step()

    figures: dict[str, list[float]] = {"whole loop": [], "FC board alone": [], "world alone (board, mocap)": []}
    for _ in range(rounds):
        figures["whole loop"].append(cpu_ms(lambda: loop.fly(1.0, GOAL), 1.0))
        figures["FC board alone"].append(cpu_ms(board_alone, 0.2))
        figures["world alone (board, mocap)"].append(cpu_ms(lambda: world.run_until(world.time_s + 0.2), 0.2))
    print(f"# {config}: thread CPU ms per simulated second, medians of {rounds} rounds")
    for name, v in figures.items():
        print(f"  {statistics.median(v):7.1f}  {name}")
    spent: Counter[str] = Counter()
    parts = {"world.run_until (in the loop)": (world, "run_until"), "loop.drain": (loop, "drain"),
             "loop.send": (loop, "send"), "streams.observe": (loop.streams, "observe"),
             "controller.act": (loop.controller, "act")}  # fmt: skip
    if loop.tof is not None:
        parts["tof.poll"] = (loop.tof, "poll")
    for name, (owner, attr) in parts.items():
        fn = getattr(owner, attr)

        def timed(*a, _fn=fn, _name=name, **k):
            t0 = time.thread_time_ns()
            try:
                return _fn(*a, **k)
            finally:
                spent[_name] += time.thread_time_ns() - t0

        setattr(owner, attr, timed)
    total = cpu_ms(lambda: loop.fly(5.0, GOAL), 5.0)
    print(f"  {total:7.1f}  whole loop, of which:")
    for name in parts:
        print(f"  {spent[name] / 5e6:7.1f}    {name}")
    flight.close()


def matmul_rates(repeats: int = 5, top: int = 25) -> None:
    """torch.profiler over model updates: each matrix product by its shapes, with its calls per update, its
    time and its rate in GFLOP/s, and the update's total time beside the products' (one thread)."""
    from torch.profiler import ProfilerActivity, profile

    fn, _ = workload("model")
    fn()
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(repeats):
            fn()
    flop = {"aten::mm": lambda a, b: 2 * a[0] * a[1] * b[1], "aten::addmm": lambda _, a, b: 2 * a[0] * a[1] * b[1],
            "aten::addmm_": lambda _, a, b: 2 * a[0] * a[1] * b[1],
            "aten::bmm": lambda a, b: 2 * a[0] * a[1] * a[2] * b[2]}  # fmt: skip
    events = prof.key_averages(group_by_input_shape=True)
    total_ms = sum(e.self_cpu_time_total for e in events) / 1e3 / repeats
    rows = [(e.self_cpu_time_total / 1e3 / repeats, e.count // repeats, e.key, e.input_shapes,
             flop[e.key](*e.input_shapes[:3]) * e.count / repeats) for e in events if e.key in flop]  # fmt: skip
    mm_ms, gflop = sum(r[0] for r in rows), sum(r[4] for r in rows) / 1e9
    print(
        f"# model update: {total_ms:.1f} ms of operators, of it {mm_ms:.1f} ms matrix products of {gflop:.2f} "
        f"GFLOP ({gflop / mm_ms * 1e3:.0f} GFLOP/s; {gflop / total_ms * 1e3:.0f} over the whole update)"
    )
    print("  ms/update  calls  GFLOP/s  operator  shapes")
    for ms, calls, key, shapes, f in sorted(rows, key=lambda r: -r[0])[:top]:
        print(f"  {ms:9.2f} {calls:6d} {f / ms / 1e6:8.0f}  {key}  {shapes[:3]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("path")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    if args.path in ("loop_split", "loop_lidar_split"):
        return loop_split("mocapvel" if args.path == "loop_split" else "lidarvel")
    if args.path == "model_matmuls":
        return matmul_rates(top=args.top)
    fn, repeats = workload(args.path)
    fn()  # warm-up
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeats):
        fn()
    prof.disable()
    stats = pstats.Stats(prof)
    total = stats.total_tt
    rows = []
    for (file, line, func), (_, calls, tottime, cumtime, _) in stats.stats.items():
        where = f"{Path(file).name}:{line}({func})" if line else func
        rows.append((tottime, cumtime, calls, where))
    print(f"# {args.path}: {repeats} repeats, {total:.2f} s profiled")
    for key, label in ((0, "own time"), (1, "cumulative")):
        print(f"\n## top by {label}\n  share  own_s   cum_s    calls  function")
        for tottime, cumtime, calls, where in sorted(rows, key=lambda r: -r[key])[: args.top]:
            share = (tottime if key == 0 else cumtime) / total
            print(f"  {100 * share:5.1f}% {tottime:6.2f} {cumtime:7.2f} {calls:8d}  {where}")


if __name__ == "__main__":
    main()
