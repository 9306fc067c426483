"""The pipeline behind `flyhil reproduce` and `flyhil sweep`: one row of the paper's table as a graph of stages
(harness/commands/reproduce.py documents them), each resumable, each writing its outputs atomically into the
row's folder, DIR/stages.json saying which are done.

`stages(row)` is the one definition of the stages and their order. `reproduce` runs them one after the other in
this process, the flights over local processes; a sweep (harness/sweep.py) runs each as a Ray task once the
stages it names in `after` are done, the flights as Ray tasks of their own.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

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
from learner.training.train import TrainingDiverged, load_config, train

# The evaluation's controllers: (folder suffix, controller, goal trim, relative position). The learnt controller
# with its goal trim, without it, its policy alone (no trim and no measured position: the paper's method), the PID.
VARIANTS = (("learnt", "model", "auto", "auto"), ("learnt_trim_off", "model", "off", "auto"),
            ("learnt_policy_alone", "model", "off", "readout"), ("pid", "pid", "auto", "auto"))  # fmt: skip


@dataclass(frozen=True)
class Row:
    """Everything one run of the pipeline depends on. Picklable: a Ray worker builds the same stages from it."""

    config: str
    yaw: str  # "off" or "on"
    preset: str
    out: Path
    schedule: Pipeline
    overrides: dict[str, Any]  # the training config's overrides (--set, --iterations, the seed)
    seed: int
    # The scenario files evaluated: the first into eval_<variant>/, each further one into eval_<stem>_<variant>/.
    scenarios: tuple[str, ...]
    command: str  # recorded in the published model's provenance and the reports
    workers: int = 1  # where the flights run: this many local processes, or with `address`, Ray tasks
    address: str | None = None


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline: its work, the stages whose outputs it reads, and the resources it holds."""

    name: str
    after: tuple[str, ...]
    work: Callable[[], None]
    cpus: int = 1
    gpus: int = 0
    voids: tuple[str, ...] = ()  # stages whose outputs are stale once this one runs (again)


class Stages:
    """DIR/stages.json: which stages are done and how long each took, rewritten atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: dict[str, float] = json.loads(path.read_text()) if path.exists() else {}

    def run(self, stage: Stage) -> bool:
        """Runs the stage unless it is done; True where it ran."""
        if stage.name in self.done:
            print(f"[{stage.name}] done earlier ({self.done[stage.name]:.0f} s), skipped")
            return False
        print(f"[{stage.name}] ...", flush=True)
        t0 = time.perf_counter()
        stage.work()
        for name in stage.voids:
            self.done.pop(name, None)
        self.done[stage.name] = time.perf_counter() - t0
        atomic_write(self.path, lambda fh: fh.write(json.dumps(self.done, indent=1).encode()))
        print(f"[{stage.name}] {self.done[stage.name]:.0f} s", flush=True)
        return True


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


def diverged_path(out: Path, r: int) -> Path:
    """Where a learnt round's training that diverged says so (`trained_rounds`)."""
    return out / f"train_r{r}" / "diverged.json"


def trained_rounds(out: Path, rounds: int) -> list[int]:
    """The rounds up to `rounds` with a controller: round 0, and each later one up to the first whose training
    diverged (a NaN or inf loss or gradient, TrainingDiverged). That round and those after it have none: a row
    goes on to its selection and evaluation with the rounds before, and its selection.json names the rest."""
    done = [0]
    for r in range(1, rounds + 1):
        if diverged_path(out, r).exists():
            break
        done.append(r)
    return done


def select(controllers: list[Path], scenario: Scenario, row: Row) -> dict:
    """Each trained round's controller flown on the drawn pairs (stage 4 of reproduce's docstring): its score,
    and the round chosen."""
    pairs = row.out / "select_pairs.toml"
    text = random_pairs(scenario, row.schedule.select_pairs, row.schedule.select_seed)
    atomic_write(pairs, lambda fh: fh.write(text.encode()))
    drawn = load_scenario(pairs)
    scores = {}
    marks = {r: diverged_path(row.out, r) for r in range(len(controllers))}
    diverged = {r: json.loads(mark.read_text())["error"] for r, mark in marks.items() if mark.exists()}
    for r in trained_rounds(row.out, len(controllers) - 1):
        jobs = plan(drawn, [f"yaw_{row.yaw}"], [row.config], str(controllers[r]), 1, row.seed, None)
        results = run_all(jobs, row.workers, row.address)
        # A success whose final second was cut off has no final error.
        errors = [x.final_position_error_cm for x in results if x.success and math.isfinite(x.final_position_error_cm)]
        scores[r] = {"successes": sum(x.success for x in results), "flights": len(results),
                     "wall_hits": sum(x.hit_wall for x in results),
                     "final_error_cm": sum(errors) / len(errors) if errors else None}  # fmt: skip
        print(f"[select] round {r}: {scores[r]}", flush=True)
    return {"pairs": str(pairs), "count": row.schedule.select_pairs, "seed": row.schedule.select_seed,
            "rounds": scores, "chosen": best_round(scores), "diverged": diverged}  # fmt: skip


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


def training_overrides(sets: list[str], seed: int, iterations: int | None = None,
                       agent_iterations: int | None = None) -> dict[str, Any]:  # fmt: skip
    """The first training's overrides: --set, the seed, then --iterations and --agent-iterations where given."""
    given = {"iterations": iterations, "agent_iterations": agent_iterations}
    return parse_set(sets) | {"seed": seed} | {k: v for k, v in given.items() if v is not None}


def model_path(row: Row) -> Path:
    return row.out / "models" / f"{row.config}-yaw-{row.yaw}.pt"


def eval_dir(row: Row, k: int, variant: str) -> Path:
    """The report folder of `variant` on the row's k-th scenario file."""
    return row.out / (f"eval_{variant}" if k == 0 else f"eval_{Path(row.scenarios[k]).stem}_{variant}")


def chosen_round(row: Row, rounds: int) -> int:
    """The round selection kept (DIR/selection.json), the last trained one where there was no selection."""
    trained = trained_rounds(row.out, rounds)
    if row.schedule.select_pairs <= 0 or rounds < 1:
        return trained[-1]
    selection = row.out / "selection.json"
    made = json.loads(selection.read_text())
    asked = (row.schedule.select_pairs, row.schedule.select_seed, {str(r) for r in trained})
    if (made.get("count"), made.get("seed"), set(made["rounds"])) != asked:
        raise ValueError(f"{selection} chose for other --rounds, --select-pairs or --select-seed: remove it, "
                         f"and 'select' from {row.out / 'stages.json'}, to choose again")  # fmt: skip
    return made["chosen"]


def stages(row: Row) -> list[Stage]:
    """The row's stages in an order that runs each after those it reads. Every option is checked here, before
    any work: a bad config, schedule or scenario file fails at once, not after the first collection."""
    s = row.schedule
    if not 0 < s.pid_minutes <= s.total_minutes:
        raise ValueError(f"--pid-minutes {s.pid_minutes} must be in (0, --total-minutes {s.total_minutes}]")
    first = load_config(row.config, row.preset, row.overrides)
    if not 0 < s.round_fraction <= 1:
        raise ValueError(f"--round-fraction {s.round_fraction} must be in (0, 1]")
    # A later round starts from the last one's networks: its KL is already at full weight.
    later_overrides = row.overrides | {
        "iterations": max(1, round(first.iterations * s.round_fraction)),
        # A fresh policy and critic (warm_agent false) get the first round's whole controller budget.
        "agent_iterations": round(first.agent_iterations * (s.round_fraction if first.warm_agent else 1)),
        # The carried-over policy and critic go on training beside the model from the round's first iteration.
        "agent_start": 0 if first.warm_agent else first.agent_start,
        "kl_warmup": 1,
    }
    later = load_config(row.config, row.preset, later_overrides)
    setting = f"yaw_{row.yaw}"
    scenarios = [load_scenario(path) for path in row.scenarios]
    for scenario in scenarios:
        if setting not in scenario.settings:
            raise ValueError(f"{scenario.path} has no setting {setting!r}")
    out, data = row.out, row.out / "data"
    yaw = row.yaw == "on"

    def collection(controller: str, minutes: float, prefix: str, episode_seconds: float, goal_seconds: float,
                   sample: bool = False) -> Callable[[], None]:  # fmt: skip
        return lambda: collect(data, row.config, minutes, controller, row.seed, episode_seconds, yaw, prefix,
                               workers=row.workers, goal_seconds=goal_seconds, sample=sample,
                               address=row.address)  # fmt: skip

    def training(r: int) -> Callable[[], None]:
        warm = out / f"train_r{r - 1}" / "checkpoint.pt" if r else None

        def work() -> None:
            if r and r - 1 not in trained_rounds(out, r - 1):
                return print(f"[train_r{r}] skipped: an earlier round diverged", flush=True)
            try:
                train(later if r else first, data, out / f"train_r{r}", warm_start=warm)
            except TrainingDiverged as e:
                if not r:  # no controller at all: the row cannot go on
                    raise
                # A learnt round that diverges ends the rounds; the row flies the ones before (trained_rounds).
                print(f"[train_r{r}] diverged, the rounds end here: {e}", flush=True)
                record = json.dumps({"round": r, "error": str(e)}, indent=1).encode()
                diverged_path(out, r).parent.mkdir(parents=True, exist_ok=True)
                atomic_write(diverged_path(out, r), lambda fh: fh.write(record))

        return work

    def unless_diverged(r: int, work: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            if r not in trained_rounds(out, r):
                return print(f"[collect_r{r + 1}] skipped: round {r} has no controller, its training diverged")
            work()

        return run

    gpus = int(first.device.startswith("cuda"))  # training on a GPU where the config asks for one
    found = [Stage("collect_pid", (), collection("explore", s.pid_minutes, "pid", s.episode_seconds, 0.0))]
    per_round = (s.total_minutes - s.pid_minutes) / max(s.rounds, 1)
    controllers = [out / f"train_r{r}" / "controller.pt" for r in range(s.rounds + 1)]
    for r in range(s.rounds + 1):
        after = ("collect_pid",) if r == 0 else (f"train_r{r - 1}", found[-1].name)
        found.append(Stage(f"train_r{r}", tuple(dict.fromkeys(after)), training(r), first.threads, gpus))
        if r < s.rounds and per_round > 0:
            rollout = collection(str(controllers[r]), per_round, f"policy{r + 1}", s.policy_episode_seconds,
                                 s.policy_goal_seconds, s.sample_policy)  # fmt: skip
            found.append(Stage(f"collect_r{r + 1}", (f"train_r{r}",), unless_diverged(r, rollout)))
    trained = tuple(f"train_r{r}" for r in range(s.rounds + 1))
    if s.select_pairs > 0 and s.rounds > 0:

        def choose() -> None:
            result = select(controllers, scenarios[0], row)
            atomic_write(out / "selection.json", lambda fh: fh.write(json.dumps(result, indent=1).encode()))

        # An evaluation from before flew another controller.
        found.append(Stage("select", trained, choose, voids=("evaluate",)))

    def evaluate() -> None:
        chosen = chosen_round(row, s.rounds)
        print(f"[select] round {chosen}'s controller is kept", flush=True)
        model = model_path(row)
        publish(controllers[chosen], model, data, row.command, chosen)
        for k, scenario in enumerate(scenarios):
            for variant, spec, trim, relative in VARIANTS:
                spec = str(model) if spec == "model" else spec
                folder = eval_dir(row, k, variant)
                planned = plan(scenario, [setting], [row.config], spec, 1, row.seed, str(folder / "recordings"))
                jobs = [replace(j, trim=trim, relative_position=relative) for j in planned]
                t0 = time.perf_counter()
                results = run_all(jobs, row.workers, row.address)
                write_report(folder, results, scenario, [setting], [row.config], spec, row.command,
                             time.perf_counter() - t0, trim)  # fmt: skip

    found.append(Stage("evaluate", (found[-1].name,), evaluate))
    return found


def run_local(row: Row) -> Stages:
    """The row's stages one after the other in this process, each skipped where it is done."""
    todo = stages(row)
    row.out.mkdir(parents=True, exist_ok=True)
    ledger = Stages(row.out / "stages.json")
    for stage in todo:
        ledger.run(stage)
    return ledger


def reproduce(args: argparse.Namespace) -> int:
    """`flyhil reproduce` (harness/commands/reproduce.py, which documents the stages), from its options."""
    row = Row(config=args.config, yaw=args.yaw, preset=args.preset, out=args.out, schedule=schedule(args),
              overrides=training_overrides(args.set, args.seed, args.iterations, args.agent_iterations),
              seed=args.seed, scenarios=(args.scenarios,), command="flyhil " + shlex.join(sys.argv[1:]),
              workers=args.workers)  # fmt: skip
    ledger = run_local(row)
    out = row.out
    print(f"controller         {model_path(row)}")
    print(
        f"reports            {out / 'eval_learnt' / 'report.md'} (learnt), {out / 'eval_learnt_trim_off'} "
        f"(no trim), {out / 'eval_learnt_policy_alone'} (its policy alone), {out / 'eval_pid'} (PID)"
    )
    print("stage wall times   " + ", ".join(f"{k} {v:.0f} s" for k, v in ledger.done.items()))
    return 0
