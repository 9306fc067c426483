"""The pipeline behind `flyhil reproduce`: its stages, each resumable, for one row of the paper's table."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch

from harness.collection import collect
from harness.commands.reproduce import Pipeline
from harness.evaluate import plan, run_all
from harness.report import write_report
from harness.scenarios import Scenario, load_scenario, random_pairs
from learner.config import from_dict
from learner.model.checkpoint import atomic_torch_save
from learner.onboard.episode import read_index
from learner.onboard.recorder import code_version
from learner.paths import atomic_write
from learner.timing import STEP_S
from learner.training.presets import composed, parse_set
from learner.training.train import load_config, train


class Stages:
    """DIR/stages.json: which stages are done and how long each took, rewritten atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: dict[str, float] = json.loads(path.read_text()) if path.exists() else {}

    def run(self, name: str, work) -> None:
        if name in self.done:
            print(f"[{name}] done earlier ({self.done[name]:.0f} s), skipped")
            return
        print(f"[{name}] ...", flush=True)
        t0 = time.perf_counter()
        work()
        self.done[name] = time.perf_counter() - t0
        atomic_write(self.path, lambda fh: fh.write(json.dumps(self.done, indent=1).encode()))
        print(f"[{name}] {self.done[name]:.0f} s", flush=True)


def publish(controller: Path, model: Path, data: Path, command: str, round_: int) -> None:
    """Copy a trained controller (its onboard parts only) to `model`, with what it was trained on: its round,
    that round's data (the PID episodes and the rounds' up to it), the command and the code version."""
    ckpt = torch.load(controller, map_location="cpu", weights_only=True)
    kinds = {"pid", *(f"policy{r}" for r in range(1, round_ + 1))}
    index = {name: e for name, e in read_index(data).items() if name.split("-")[0] in kinds}
    steps = sum(e["steps"] for e in index.values())
    ckpt["provenance"] = {"command": command, "code_version": code_version(), "round": round_,
                          "episodes": len(index), "model_steps": steps,
                          "flight_minutes": round(steps * STEP_S / 60, 2)}  # fmt: skip
    model.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save(ckpt, model)


def select(controllers: list[Path], scenario: Scenario, setting: str, config: str, args: argparse.Namespace
           ) -> dict:  # fmt: skip
    """Each round's controller flown on the drawn pairs (stage 4 of the module's docstring): its score, and the
    round chosen."""
    pairs = args.out / "select_pairs.toml"
    text = random_pairs(scenario, args.select_pairs, args.select_seed)
    atomic_write(pairs, lambda fh: fh.write(text.encode()))
    drawn = load_scenario(pairs)
    scores = {}
    for r, controller in enumerate(controllers):
        results = run_all(plan(drawn, [setting], [config], str(controller), 1, args.seed, None), args.workers)
        # A success whose final second was cut off has no final error.
        errors = [x.final_position_error_cm for x in results if x.success and math.isfinite(x.final_position_error_cm)]
        scores[r] = {"successes": sum(x.success for x in results), "flights": len(results),
                     "wall_hits": sum(x.hit_wall for x in results),
                     "final_error_cm": sum(errors) / len(errors) if errors else None}  # fmt: skip
        print(f"[select] round {r}: {scores[r]}", flush=True)
    return {"pairs": str(pairs), "count": args.select_pairs, "seed": args.select_seed, "rounds": scores,
            "chosen": best_round(scores)}  # fmt: skip


def best_round(scores: dict[int, dict]) -> int:
    """The most successes, then the fewest wall hits, then the lowest final error; on a tie the later round."""

    def rank(r: int) -> tuple:
        error = scores[r]["final_error_cm"]
        return scores[r]["successes"], -scores[r]["wall_hits"], -(math.inf if error is None else error), r

    return max(scores, key=rank)


def schedule(args: argparse.Namespace) -> Pipeline:
    """The schedule: Pipeline's defaults, the presets' [pipeline] tables, then the options given."""
    raw = asdict(Pipeline()) | composed(args.config, args.preset).get("pipeline", {})
    given = {k: v for k, v in vars(args).items() if k in raw and v is not None}
    return from_dict(Pipeline, raw | given, f"--preset {args.preset} [pipeline]")


def reproduce(args: argparse.Namespace) -> int:
    """`flyhil reproduce` (harness/commands/reproduce.py, which documents the stages), from its options."""
    args = argparse.Namespace(**(vars(args) | asdict(schedule(args))))
    if not 0 < args.pid_minutes <= args.total_minutes:
        raise ValueError(f"--pid-minutes {args.pid_minutes} must be in (0, --total-minutes {args.total_minutes}]")
    given = {"iterations": args.iterations, "agent_iterations": args.agent_iterations}
    overrides = parse_set(args.set) | {"seed": args.seed} | {k: v for k, v in given.items() if v is not None}
    first = load_config(args.config, args.preset, overrides)  # a bad config fails now, not after the first collection
    if not 0 < args.round_fraction <= 1:
        raise ValueError(f"--round-fraction {args.round_fraction} must be in (0, 1]")
    # A later round starts from the last one's networks: its KL is already at full weight.
    later = overrides | {
        "iterations": max(1, round(first.iterations * args.round_fraction)),
        # A fresh policy and critic (warm_agent false) get the first round's whole controller budget.
        "agent_iterations": round(first.agent_iterations * (args.round_fraction if first.warm_agent else 1)),
        # The carried-over policy and critic go on training beside the model from the round's first iteration.
        "agent_start": 0 if first.warm_agent else first.agent_start,
        "kl_warmup": 1,
    }
    scenario = load_scenario(args.scenarios)
    setting = f"yaw_{args.yaw}"
    if setting not in scenario.settings:
        raise ValueError(f"{scenario.path} has no setting {setting!r}")
    out, data = args.out, args.out / "data"
    out.mkdir(parents=True, exist_ok=True)
    stages = Stages(out / "stages.json")
    yaw = args.yaw == "on"

    def collect_with(controller: str, minutes: float, prefix: str, episode_seconds: float, goal_seconds: float,
                     sample: bool = False):  # fmt: skip
        return lambda: collect(data, args.config, minutes, controller, args.seed, episode_seconds, yaw, prefix,
                               workers=args.workers, goal_seconds=goal_seconds, sample=sample)  # fmt: skip

    stages.run("collect_pid", collect_with("explore", args.pid_minutes, "pid", args.episode_seconds, 0.0))
    per_round = (args.total_minutes - args.pid_minutes) / max(args.rounds, 1)
    run_dirs = [out / f"train_r{r}" for r in range(args.rounds + 1)]
    controllers = [run_dir / "controller.pt" for run_dir in run_dirs]
    for r, run_dir in enumerate(run_dirs):
        cfg = load_config(args.config, args.preset, later if r else overrides)
        warm = run_dirs[r - 1] / "checkpoint.pt" if r else None
        stages.run(
            f"train_r{r}", lambda run_dir=run_dir, cfg=cfg, warm=warm: train(cfg, data, run_dir, warm_start=warm)
        )
        if r < args.rounds and per_round > 0:
            rollout = collect_with(str(controllers[r]), per_round, f"policy{r + 1}", args.policy_episode_seconds,
                                   args.policy_goal_seconds, args.sample_policy)  # fmt: skip
            stages.run(f"collect_r{r + 1}", rollout)
    chosen = args.rounds
    if args.select_pairs > 0 and len(controllers) > 1:
        selection = out / "selection.json"

        def choose() -> None:
            result = select(controllers, scenario, setting, args.config, args)
            atomic_write(selection, lambda fh: fh.write(json.dumps(result, indent=1).encode()))
            stages.done.pop("evaluate", None)  # an evaluation from before it flew another controller

        stages.run("select", choose)
        made = json.loads(selection.read_text())
        asked = (args.select_pairs, args.select_seed, {str(r) for r in range(len(controllers))})
        if (made.get("count"), made.get("seed"), set(made["rounds"])) != asked:
            raise ValueError(f"{selection} chose for other --rounds, --select-pairs or --select-seed: remove it, "
                             f"and 'select' from {stages.path}, to choose again")  # fmt: skip
        chosen = made["chosen"]
        print(f"[select] round {chosen}'s controller is kept", flush=True)
    model = out / "models" / f"{args.config}-yaw-{args.yaw}.pt"
    publish(controllers[chosen], model, data, "flyhil " + shlex.join(sys.argv[1:]), chosen)

    def evaluate() -> None:
        # The learnt controller with its goal trim, without it, its policy alone (no trim and no measured
        # position: the paper's method), and the PID.
        for name, spec, trim, relative in (("learnt", str(model), "auto", "auto"),
                                           ("learnt_trim_off", str(model), "off", "auto"),
                                           ("learnt_policy_alone", str(model), "off", "readout"),
                                           ("pid", "pid", "auto", "auto")):  # fmt: skip
            recordings = str(out / f"eval_{name}" / "recordings")
            planned = plan(scenario, [setting], [args.config], spec, 1, args.seed, recordings)
            jobs = [replace(j, trim=trim, relative_position=relative) for j in planned]
            t0 = time.perf_counter()
            results = run_all(jobs, args.workers)
            command = "flyhil " + shlex.join(sys.argv[1:])
            write_report(out / f"eval_{name}", results, scenario, [setting], [args.config], spec, command,
                         time.perf_counter() - t0, trim)  # fmt: skip

    stages.run("evaluate", evaluate)
    print(f"controller         {model}")
    print(
        f"reports            {out / 'eval_learnt' / 'report.md'} (learnt), {out / 'eval_learnt_trim_off'} "
        f"(no trim), {out / 'eval_learnt_policy_alone'} (its policy alone), {out / 'eval_pid'} (PID)"
    )
    print("stage wall times   " + ", ".join(f"{k} {v:.0f} s" for k, v in stages.done.items()))
    return 0
