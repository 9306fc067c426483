"""Learner benchmark at the mocapvel preset's sizes (z 32, s 32, m 32, 128-wide MLPs), on the CPU.

Prints one figure per line, each followed by a baseline measured in the same run:
  onboard_step_ms         median filter + policy step of the controller at batch 1, one thread (goal < 1 ms);
                          baselines: the same step as before the speed work (the same actions, checked), and
                          one 2-layer 128-wide MLP forward at batch 1, the framework's per-call floor
  tof_fix_ms              median ToF position fix of a hovering drone, as the LiDAR rows' goal trim makes one
                          every step (learner.onboard.tof_position); baseline: the onboard step above
  model_iters_per_s       model updates (ELBO + reward, backprop through 40 steps, Adam) at batch 64;
                          baselines: today's implementation before the speed work (benchmarks/reference.py),
                          the same update with autograd through the filter's scan instead of its hand-written
                          backward (learner/model/scan.py), and a deterministic GRU of the same width trained on
                          the same windows
  controller_iters_per_s  actor + critic updates (filter pass, the preset's 25 imagined steps, both optimisers) at
                          batch 128;
                          baselines: the implementation before the speed work, and the same with a 1-step horizon
The rates are medians over --rounds rounds of --repeats updates each, new and baseline alternating.

    python benchmarks/bench_learner.py [--repeats N] [--rounds K] [--threads T]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from learner.model.agent import Policy, Value
from learner.model.inputs import ACT_DIM, GOAL_DIM
from learner.model.vld import VLD, mlp, relative_goal_dim
from learner.onboard.controller import LearntController
from learner.onboard.devices import layout_path
from learner.onboard.episode import Episode
from learner.onboard.tof_layout import read_layout
from learner.onboard.tof_position import TofLocator, body_to_room
from learner.training.imagination import actor_gradients, agent_losses, polyak
from learner.training.losses import model_loss
from learner.training.synthetic import flight, flights
from learner.training.train import TrainConfig, imagination_starts, load_config
from learner.training.windows import Windows

sys.path.insert(0, str(Path(__file__).parent))
from reference import autograd_scan, reference_controller, reference_filter


def per_second(fn, repeats: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return repeats / (time.perf_counter() - t0)


def alternating(fns: dict, repeats: int, rounds: int) -> dict[str, float]:
    """Median rate of each function over `rounds` rounds, the functions alternating within each round, so a
    load that comes and goes on a shared machine weighs on all of them alike."""
    for fn in fns.values():
        fn()  # warm-up
    rates = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(repeats):
                fn()
            rates[name].append(repeats / (time.perf_counter() - t0))
    return {name: statistics.median(r) for name, r in rates.items()}


def reference(fn):
    """fn run with today's implementation before the speed work (benchmarks/reference.py)."""

    def wrapped():
        with reference_filter():
            fn()

    return wrapped


def onboard_ms(model: VLD, policy: Policy, data, obs_slices, steps: int = 500, clock=time.thread_time
               ) -> tuple[float, float, float]:  # fmt: skip
    """Median step of the controller, of the same controller stepping as before the speed work
    (benchmarks/reference.py), the two alternating step by step on the same flight, and of one MLP. `clock`:
    the thread's CPU time by default, which a machine shared with other work does not inflate by the time the
    step waits for a core (time.perf_counter for the wall time)."""
    torch.set_num_threads(1)
    readout = model.reward if model.cfg.relative_goal else None  # onboard as saved by `flyhil train`
    ctrl = LearntController(model.filter, policy, data, obs_slices, readout=readout)
    today = reference_controller(LearntController(model.filter, policy, data, obs_slices, readout=readout))
    ep = flight("bench", steps=steps + 10)
    committed = np.zeros((2, 8, 4), np.float32)
    times, times_today = [], []
    for t in range(steps + 10):
        t0 = clock()
        a = ctrl.act(ep.obs[t], committed, ep.goal[t])
        t1 = clock()
        b = today.act(ep.obs[t], committed, ep.goal[t])
        times.append(t1 - t0)
        times_today.append(clock() - t1)
        if not np.array_equal(a, b):
            raise AssertionError(f"step {t}: the onboard step's action differs from today's")
        committed = np.stack([committed[1], a])
    net, x = mlp(64, 64, (128, 128)), torch.zeros(1, 64)
    floor = []
    with torch.no_grad():
        for _ in range(steps):
            t0 = clock()
            net(x)
            floor.append(clock() - t0)
    return tuple(1e3 * statistics.median(v) for v in (times[10:], times_today[10:], floor))


def tof_fix_ms(steps: int = 300) -> float:
    """Hovering within a centimetre of one point, slightly tilted: each step's ranges are the locator's own
    prediction there plus 3 mm of noise, and each fix starts from the last, as the controller's do."""
    locator = TofLocator(read_layout(layout_path("flyhil_quad_tof.toml")))
    rng = np.random.default_rng(0)
    rotation, hover = body_to_room(0.02, -0.03, 0.4), np.array([0.3, -0.4, 1.0])
    readings = [locator.predict(hover + rng.normal(0.0, 0.01, 3), rotation)[0] + rng.normal(0.0, 0.003, 24)
                for _ in range(steps)]  # fmt: skip
    times, start = [], hover
    for ranges in readings:
        t0 = time.perf_counter()
        fix = locator.locate(ranges, rotation, start)
        times.append(time.perf_counter() - t0)
        start = fix if np.isfinite(fix).all() else start
    return 1e3 * statistics.median(times)


@dataclasses.dataclass
class Setup:
    """The mocapvel preset's learner at its sizes on synthetic flights, and one model batch of their windows."""

    cfg: TrainConfig
    rng: np.random.Generator
    eps: list[Episode]
    model: VLD
    policy: Policy
    value: Value
    batch: dict[str, torch.Tensor]
    obs_dim: int


def setup() -> Setup:
    cfg = load_config("mocapvel")
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    eps = flights(4, steps=400)
    windows = Windows(eps, cfg.data)
    obs_dim = windows.x[0].shape[1]
    model = VLD(cfg.vld, obs_dim, ACT_DIM, GOAL_DIM)
    state_dim = cfg.vld.z_dim + cfg.vld.s_dim
    goal_dim = GOAL_DIM + relative_goal_dim(cfg.vld)  # the preset's policy also sees the relative goal
    policy, value = Policy(state_dim, goal_dim, cfg.agent), Value(state_dim, goal_dim, cfg.agent)
    batch = {k: torch.from_numpy(v) for k, v in windows.sample(cfg.model_batch, rng).items()}
    return Setup(cfg, rng, eps, model, policy, value, batch, obs_dim)


def model_updater(s: Setup):
    """One model update (loss, backward, clip, Adam) on the setup's batch, as `flyhil train` makes it."""
    cfg, model = s.cfg, s.model
    opt = torch.optim.Adam(model.parameters(), cfg.model_lr)

    def model_step():
        loss, _ = model_loss(model, s.batch, cfg.loss, 1.0)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()

    return model_step


def agent_updater(s: Setup):
    """agent_step(horizon): one actor and one critic update from imagined rollouts of that horizon."""
    cfg, policy, value = s.cfg, s.policy, s.value
    target = copy.deepcopy(value).requires_grad_(False)
    opt_policy = torch.optim.Adam(policy.parameters(), cfg.agent.policy_lr)
    opt_value = torch.optim.Adam(value.parameters(), cfg.agent.value_lr)

    def agent_step(horizon: int):
        agent_cfg = dataclasses.replace(cfg.agent, horizon=horizon)
        start = imagination_starts(s.model, s.batch, agent_cfg.batch, s.rng)
        actor_loss, critic_loss, _ = agent_losses(s.model, policy, value, target, start, agent_cfg, 0)
        actor_gradients(actor_loss, policy)
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        opt_policy.step()
        opt_value.zero_grad()
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(value.parameters(), cfg.grad_clip)
        opt_value.step()
        polyak(target, value, agent_cfg.target_rate)

    return agent_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="default: the preset's, as `flyhil train` runs")
    args = ap.parse_args()
    s = setup()
    cfg, model, policy, batch = s.cfg, s.model, s.policy, s.batch
    threads = args.threads or cfg.threads  # one thread was the faster for these small networks

    step_ms, today_ms, floor_ms = onboard_ms(model, policy, cfg.data, s.eps[0].obs_slices)
    wall_ms, wall_today_ms, _ = onboard_ms(model, policy, cfg.data, s.eps[0].obs_slices, clock=time.perf_counter)
    torch.set_num_threads(threads)
    print(f"onboard_step_ms {step_ms:.3f}  baseline_today_ms {today_ms:.3f}  ratio {today_ms / step_ms:.2f}  "
          f"baseline_one_mlp_ms {floor_ms:.3f}  goal_ms 1.0  (thread CPU time; wall {wall_ms:.3f} beside "
          f"{wall_today_ms:.3f})")  # fmt: skip
    print(f"tof_fix_ms {tof_fix_ms():.3f}  baseline_onboard_step_ms {step_ms:.3f}")

    model_step = model_updater(s)
    gru = torch.nn.GRU(s.obs_dim + ACT_DIM, cfg.vld.hidden[-1], batch_first=True)
    head = torch.nn.Linear(cfg.vld.hidden[-1], s.obs_dim)
    gru_opt = torch.optim.Adam([*gru.parameters(), *head.parameters()], cfg.model_lr)

    def gru_step():
        h, _ = gru(torch.cat([batch["x"], batch["u"]], -1)[:, :-1])
        loss = ((head(h) - batch["x"][:, 1:]) ** 2).mean()
        gru_opt.zero_grad()
        loss.backward()
        gru_opt.step()

    def autograd_step():
        with autograd_scan():
            model_step()

    fns = {"new": model_step, "today": reference(model_step), "autograd": autograd_step, "gru": gru_step}
    r = alternating(fns, args.repeats, args.rounds)
    print(f"model_iters_per_s {r['new']:.2f}  baseline_today_iters_per_s {r['today']:.2f}  "
          f"ratio {r['new'] / r['today']:.2f}  baseline_autograd_scan_iters_per_s {r['autograd']:.2f}  "
          f"ratio {r['new'] / r['autograd']:.2f}  baseline_gru_iters_per_s {r['gru']:.2f}  "
          f"(batch {cfg.model_batch}, {threads} threads)")  # fmt: skip

    agent_step = agent_updater(s)
    full = lambda: agent_step(cfg.agent.horizon)  # noqa: E731
    r = alternating({"new": full, "today": reference(full), "h1": lambda: agent_step(1)}, args.repeats, args.rounds)
    print(
        f"controller_iters_per_s {r['new']:.2f}  baseline_today_iters_per_s {r['today']:.2f}  "
        f"ratio {r['new'] / r['today']:.2f}  baseline_horizon1_iters_per_s {r['h1']:.2f}  "
        f"(batch {cfg.agent.batch}, horizon {cfg.agent.horizon}, {threads} threads)"
    )


if __name__ == "__main__":
    main()
