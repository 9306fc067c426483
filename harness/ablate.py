"""`flyhil ablate`: which of the default preset's departures from the paper carry the result (docs/ablation.md).

An ablation file (ablations/*.toml) names a row (configuration, yaw), two presets (`paper`: the paper's method,
`default`: the one with the departures), the directions, the training seeds and the evaluation files. The
variants come from the departures table of docs/learner.md and the two resolved presets, one per table row
(the row is the unit: its keys are the ones that cannot work apart):
  add     `paper` + the departure: the row's keys set to the `default` preset's values;
  remove  `default` - the departure: the row's keys set to the `paper` preset's values;
each beside its base preset alone, plus the file's own [[variants]] (a base and `--set` items, as the paper's
ablation: agent.model_gradient, agent.critic). A row none of whose keys differ for the configuration makes no
variant, so a new row of the table is a new variant.

Every (variant, training seed) is a cell, run as Ray tasks through the pipeline of `flyhil reproduce`
(harness/pipeline.py's `stages`, each stage through harness/sweep.py's `run_stage`), then flown by its policy
alone (no goal trim, no measured position) on every evaluation file. Two protocols:
  full    the whole pipeline per cell: its own PID collection, rounds and selection;
  round0  one PID collection per training seed (OUT/data/seed<N>/), every variant trained round 0 on those
          same episodes; a variant that changes nothing before round 1 is moot and listed, not run. Cells
          whose model phase is the default preset's to the bit begin where the seed's one shared model phase
          ended (OUT/data/seed<N>/model_phase; learner/training/train.py's `model_phase_key`).
A cell is done once its OUT/cells/<variant>/seed<N>/cell.json is written (its resolved config, commit and wall
times); a rerun skips done cells and resumes the others stage by stage. OUT/table.md and OUT/table.csv hold
mean +- sd across the seeds of success, time to success, final position error and wall hits per evaluation
group, with the protocol, the iteration counts and the compute stated. OUT/.gitignore keeps checkpoints,
episodes and stage logs out of a commit of the folder, so a committed folder given as --out resumes it;
--export DIR copies what such a commit keeps into DIR after each finished cell.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import math
import os
import re
import shlex
import statistics
import time
from argparse import Namespace
from collections.abc import Callable
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from harness.commands.evaluate import check_out_dir
from harness.pipeline import VARIANTS, Row, Stage, Stages, chosen_round, schedule, stages
from harness.processes import connect
from harness.report import CONFIG_NAMES, SETTING_TITLES
from harness.results import (
    ABLATION_DEFAULTS,
    MEASURES,
    MOOT,
    PENDING,
    departure_rows,
    md_cell,
    mean_std,
    read_flights,
    worth_text,
)
from harness.sweep import IN_CLUSTER, read_toml, run_stage
from learner.onboard.recorder import code_version
from learner.onboard.streams import CONFIGS
from learner.paths import atomic_write
from learner.training.presets import merge, parse_set
from learner.training.train import TrainConfig, adopt_model_phase, load_config, model_phase_key, resolve, train

DOC = Path(__file__).resolve().parents[1] / "docs" / "learner.md"
PROTOCOLS = ("full", "round0")
DIRECTIONS = {"add": ("paper", "default", "+"), "remove": ("default", "paper", "-")}  # base, values from, sign
# Iteration counts that `iteration_scale` scales, each preset's schedule kept in proportion.
COUNTS = ("iterations", "agent_start", "agent_iterations", "reward_iterations", "kl_warmup")
# Keys that act only where a round starts from another's checkpoint: round 0 trains the same without them.
AFTER_ROUND0 = ("warm_agent",)
# The PID collection's schedule: the round0 protocol shares one collection, so no variant may change it.
COLLECTION = ("pid_minutes", "episode_seconds")
POLICY_ALONE = next(v for v in VARIANTS if v[0] == "learnt_policy_alone")  # (name, "model", trim, position)
# What a commit of the output folder keeps: the table, the file, each cell's record, flights, training log and
# selection, and the stage times (the shared collections' and model phases' are in no record, and the table
# counts them). The rest (episodes, checkpoints, stage logs) is rebuilt where it is missing.
GITIGNORE = """# flyhil ablate: commit the table and the cells' records; the rest is rebuilt where missing
*
!*/
!.gitignore
!ablation.toml
!ablation.json
!ablate.log
!table.md
!table.csv
!worth.csv
!cell.json
!flights_*.csv
!train_log.jsonl
!selection.json
!stages.json
"""


@dataclass(frozen=True)
class Departure:
    """A row of docs/learner.md's departures table: its first column and the config keys it names."""

    name: str
    keys: tuple[str, ...]


def departures(doc: Path = DOC) -> list[Departure]:
    """The departures table's rows that name config keys (the flight-time rows name none)."""
    return [Departure(name, keys) for name, keys in departure_rows(doc.read_text()) if keys]


@dataclass(frozen=True)
class ExplicitVariant:
    """A [[variants]] table: a base (`paper` or `default`, the file's presets) and --set items on it."""

    name: str
    base: str
    set: tuple[str, ...] = ()
    label: str | None = None
    # Rows of the departures table (each named by one of its keys) changed together: on `default`, set to the
    # paper preset's values; on `paper`, to the default preset's. `set` applies after them.
    departures: tuple[str, ...] = ()


@dataclass(frozen=True)
class Needs:
    """A [[needs]] table: in one direction, a departure that cannot work without others; its variant carries
    them too, and the table says why."""

    departure: str  # any key of its row
    also: tuple[str, ...]  # any key of each row it needs
    direction: str
    why: str


@dataclass(frozen=True)
class Ablation:
    """An ablation file; docs/ablation.md describes each key."""

    config: str
    seeds: tuple[int, ...]
    evaluations: dict[str, tuple[str, ...]]  # group name -> scenario files (e.g. nine, drawn)
    yaw: str = ABLATION_DEFAULTS["yaw"]
    protocol: str = ABLATION_DEFAULTS["protocol"]
    paper: str = "paper"
    default: str = "default"
    directions: tuple[str, ...] = ("add", "remove")
    departures: tuple[str, ...] = ()  # only these rows (each named by one of its keys); empty: every row
    set: tuple[str, ...] = ()  # --set items on every cell, under the variant's own keys
    iteration_scale: float = 1.0
    pipeline: dict = field(default_factory=dict)
    variants: tuple[ExplicitVariant, ...] = ()
    needs: tuple[Needs, ...] = ()


@dataclass(frozen=True)
class Variant:
    """One row of the table: a base preset and the overlay laid on it (pipeline keys under "pipeline")."""

    name: str  # its folder
    label: str
    preset: str
    overlay: dict[str, Any]
    departure: str | None = None
    why: str | None = None  # why it carries other departures ([[needs]])
    against: str | None = None  # the variant it changes: its direction's base, or an explicit variant's base
    sign: str = ""  # "+": the departure added to the paper preset; "-": removed from the default one
    carries: tuple[str, ...] = ()  # the departures it carries ([[needs]]) or changes ([[variants]]), by name

    def worth_row(self) -> dict[str, Any]:
        """What worth.csv says of the variant itself, beside its figures."""
        return {"name": self.name, "variant": self.label, "departure": self.departure or "",
                "with": "; ".join(self.carries), "direction": self.sign, "against": self.against}  # fmt: skip


@dataclass(frozen=True)
class Step:
    """A pipeline stage as a cell runs it (Stage without its work, which the task rebuilds from the row)."""

    name: str
    after: tuple[str, ...]
    cpus: int
    gpus: int


@dataclass(frozen=True)
class ModelPhase:
    """A training seed's shared model phase (round0): the default preset's round-0 training up to the end of
    its model phase, in OUT/data/seed<N>/model_phase, where every cell with the same `model_phase_key` begins."""

    out: Path
    config: str
    preset: str
    overrides: dict[str, Any]

    def train_config(self) -> TrainConfig:
        return load_config(self.config, self.preset, self.overrides | {"agent_iterations": 0})


@dataclass(frozen=True)
class Cell:
    """A variant trained with one seed: its pipeline row and the stages this protocol runs of it."""

    variant: Variant
    seed: int
    row: Row
    steps: tuple[Step, ...]
    protocol: str
    evaluations: dict[str, tuple[str, ...]]
    model_phase: ModelPhase | None = None  # where its training begins, if not at iteration 0

    @property
    def begun(self) -> bool:
        """Its round-0 training has a checkpoint: it goes on from there, not from a shared model phase."""
        return (self.row.out / "train_r0" / "checkpoint.pt").exists()

    @property
    def record(self) -> Path:
        return self.row.out / "cell.json"

    @property
    def trained(self) -> bool:
        """Every stage the protocol runs of it is done: only its flights are left."""
        return {s.name for s in self.steps} <= set(Stages(self.row.out / "stages.json").done)


def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def load_ablation(path: Path) -> Ablation:
    """The ablation file, typed and checked; any mistake is a one-line error naming the file and the key."""
    raw = read_toml(path, Ablation)
    if missing := sorted({"config", "seeds", "evaluations"} - set(raw)):
        raise ValueError(f"{path}: needs {missing}")
    tables = {}
    for key, cls, required in (("variants", ExplicitVariant, {"name", "base"}),
                               ("needs", Needs, {"departure", "also", "direction", "why"})):  # fmt: skip
        names = {f.name for f in fields(cls)}
        tables[key] = []
        for i, v in enumerate(raw.pop(key, [])):
            if not isinstance(v, dict) or set(v) - names or not required <= set(v):
                raise ValueError(f"{path}: {key}[{i}]: needs {sorted(required)}; known: {sorted(names)}")
            tables[key].append(cls(**{k: _tuple(x) for k, x in v.items()}))
    evaluations = raw.pop("evaluations")
    if not isinstance(evaluations, dict) or not evaluations:
        raise ValueError(f"{path}: evaluations must be a table of groups, e.g. nine = ['scenarios/fly_to_marker.toml']")
    for group, files in evaluations.items():
        if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
            raise ValueError(f"{path}: evaluations.{group} must be a list of scenario files, not {files!r}")
    ab = Ablation(**{k: _tuple(v) for k, v in raw.items()}, variants=tuple(tables["variants"]),
                  needs=tuple(tables["needs"]), evaluations={g: tuple(f) for g, f in evaluations.items()})  # fmt: skip
    _check(ab, path)
    return ab


def _check(ab: Ablation, where: Path) -> None:
    """The file's own keys; the presets, overrides and schedules are checked when the cells are built."""
    if ab.config not in CONFIGS:
        raise ValueError(f"{where}: config {ab.config!r} is not one of {sorted(CONFIGS)}")
    if ab.yaw not in ("off", "on"):
        raise ValueError(f"{where}: yaw {ab.yaw!r} is not 'off' or 'on'")
    if ab.protocol not in PROTOCOLS:
        raise ValueError(f"{where}: protocol {ab.protocol!r} is not one of {list(PROTOCOLS)}")
    seeds = ab.seeds
    if not isinstance(seeds, tuple) or not seeds or not all(type(s) is int and s >= 0 for s in seeds):
        raise ValueError(f"{where}: seeds must be a list of training seeds (integers >= 0), not {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{where}: seeds {list(seeds)} name a seed twice")
    if not isinstance(ab.directions, tuple) or set(ab.directions) - set(DIRECTIONS):
        raise ValueError(f"{where}: directions {ab.directions!r}: each one of {sorted(DIRECTIONS)}")
    for name in ("paper", "default"):
        if not isinstance(getattr(ab, name), str):
            raise ValueError(f"{where}: {name} must be a preset string, e.g. 'paper' or 'default,mine.toml'")
    for name in ("set", "departures"):
        value = getattr(ab, name)
        if not isinstance(value, tuple) or not all(isinstance(x, str) for x in value):
            raise ValueError(f"{where}: {name} must be a list of strings, not {value!r}")
    if not isinstance(ab.iteration_scale, int | float) or not 0 < ab.iteration_scale <= 1:
        raise ValueError(f"{where}: iteration_scale {ab.iteration_scale!r} must be in (0, 1]")
    if ab.iteration_scale != 1 and ab.protocol != "round0":
        raise ValueError(f"{where}: iteration_scale is for the round0 protocol; the full one runs each preset's own")
    if not isinstance(ab.pipeline, dict):
        raise ValueError(f"{where}: [pipeline] must be a table of the schedule's keys")
    stems = [Path(f).stem for files in ab.evaluations.values() for f in files]
    if len(set(stems)) != len(stems):
        raise ValueError(f"{where}: evaluations name two files of one name: {stems}")
    for v in ab.variants:
        if v.base not in ("paper", "default"):
            raise ValueError(f"{where}: variant {v.name!r}: base {v.base!r} is not 'paper' or 'default'")
        if not isinstance(v.set, tuple) or not all(isinstance(x, str) for x in v.set):
            raise ValueError(f"{where}: variant {v.name!r}: set must be a list of KEY=VALUE strings")
        if not isinstance(v.departures, tuple) or not all(isinstance(x, str) for x in v.departures):
            raise ValueError(f"{where}: variant {v.name!r}: departures must be a list of keys of the table's rows")
    for n in ab.needs:
        if n.direction not in DIRECTIONS:
            raise ValueError(f"{where}: needs {n.departure!r}: direction {n.direction!r} is not one of "
                             f"{sorted(DIRECTIONS)}")  # fmt: skip
        if not isinstance(n.also, tuple) or not n.also or not all(isinstance(x, str) for x in n.also):
            raise ValueError(f"{where}: needs {n.departure!r}: also must be a list of keys of the rows it needs")


def _flat(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def resolved(config: str, preset: str) -> dict[str, Any]:
    """The preset's training config and schedule as flat keys, as the departures table names them."""
    plan = schedule(Namespace(config=config, preset=preset))
    return _flat(resolve(config, preset)) | {f"pipeline.{k}": v for k, v in asdict(plan).items()}


def variants(ab: Ablation, where: Path, doc: Path = DOC) -> list[Variant]:
    """The table's rows: each direction's base alone, then each departure that differs for the configuration,
    then the file's own variants."""
    values = {role: resolved(ab.config, getattr(ab, role)) for role in ("paper", "default")}
    rows = departures(doc)
    by_key = {k: d for d in rows for k in d.keys}
    if unknown := [k for k in ab.departures if k not in by_key]:
        raise ValueError(f"{where}: departures {unknown}: no row of {doc.name}'s table names them; keys: "
                         f"{sorted(by_key)}")  # fmt: skip
    if unknown := [k for n in ab.needs for k in (n.departure, *n.also) if k not in by_key]:
        raise ValueError(f"{where}: needs names {unknown}: no row of {doc.name}'s table names them")
    needs = {(n.direction, by_key[n.departure].name): n for n in ab.needs}
    chosen = [by_key[k] for k in ab.departures] if ab.departures else rows
    found = []
    for direction in ab.directions:
        base, source, sign = DIRECTIONS[direction]
        found.append(Variant(base, f"{base} preset", getattr(ab, base), {}))
        for d in chosen:
            need, group = needs.get((direction, d.name)), [d]
            for g in group:  # the rows it needs, and theirs in turn
                more = needs.get((direction, g.name))
                group += [r for r in (by_key[k] for k in (more.also if more else ())) if r not in group]
            keys = [k for g in group for k in g.keys]
            overlay = {k: values[source][k] for k in keys if values[source].get(k) != values[base].get(k)}
            if any(values[source].get(k) != values[base].get(k) for k in d.keys):
                word = "+" if sign == "+" else "−"
                label = f"{base} {word} {d.name}" + (f" (with {'; '.join(g.name for g in group[1:])})" if need else "")
                found.append(Variant(f"{base}{sign}{d.keys[0]}", label, getattr(ab, base), _nested(overlay), d.name,
                                     need.why if need else None, base, sign,
                                     tuple(g.name for g in group[1:]) if need else ()))  # fmt: skip
    for v in ab.variants:
        if unknown := [k for k in v.departures if k not in by_key]:
            raise ValueError(f"{where}: variant {v.name!r}: departures {unknown}: no row of {doc.name}'s table names "
                             "them")  # fmt: skip
        source = "paper" if v.base == "default" else "default"
        keys = [k for d in dict.fromkeys(by_key[k] for k in v.departures) for k in d.keys]
        overlay = _nested({k: values[source][k] for k in keys if values[source].get(k) != values[v.base].get(k)})
        changed = [f"{'−' if v.base == 'default' else '+'} {by_key[k].name}" for k in v.departures] + list(v.set)
        # Departures alone and nothing else: read as the direction's variants are, their worth together.
        sign = ("-" if v.base == "default" else "+") if v.departures and not v.set else ""
        found.append(Variant(v.name, v.label or f"{v.base} {', '.join(changed)}", getattr(ab, v.base),
                             merge(overlay, parse_set(list(v.set))), against=v.base, sign=sign,
                             carries=tuple(by_key[k].name for k in v.departures)))  # fmt: skip
    names = [v.name for v in found]
    if dupes := sorted({n for n in names if names.count(n) > 1}):
        raise ValueError(f"{where}: two variants of one name {dupes}: rename one of the [[variants]]")
    for n in names:
        if not re.fullmatch(r"[\w.+-]+", n):
            raise ValueError(f"{where}: variant name {n!r}: letters, digits and . _ + - only (it is a folder)")
    return found


def _builds(cfg: Any) -> None:
    """The config's networks can be built: the checks their constructors make (a relative goal without the
    readout head, knots that do not divide the sub-actions) fail here, not when the training starts."""
    from learner.model.agent import Policy
    from learner.model.inputs import ACT_DIM, GOAL_DIM
    from learner.model.vld import VLD, relative_goal_dim

    VLD(cfg.vld, 1, ACT_DIM, GOAL_DIM)
    Policy(cfg.vld.z_dim + cfg.vld.s_dim, GOAL_DIM + relative_goal_dim(cfg.vld), cfg.agent)


def _scaled(config: str, preset: str, overrides: dict, scale: float) -> dict[str, int]:
    """The iteration counts of the resolved config times `scale` (each at least 1 where it was)."""
    if scale == 1:
        return {}
    cfg = load_config(config, preset, overrides)
    return {k: max(1, round(getattr(cfg, k) * scale)) if getattr(cfg, k) else 0 for k in COUNTS}


def cells(ab: Ablation, path: Path, out: Path, cores: int) -> tuple[list[Cell], dict[int, Row], list[Variant]]:
    """Every (variant, seed) cell with its row and stages, the shared collections (round0) and the moot variants,
    all built, and so every preset, key and schedule checked, now."""
    evaluations = tuple(str(Path(f).resolve()) if Path(f).is_file() else f for g in ab.evaluations.values()
                        for f in g)  # fmt: skip
    protocol = {"rounds": 0} if ab.protocol == "round0" else {}

    def built(v: Variant) -> tuple[Any, dict, dict]:
        """The variant's schedule, training overrides and round-0 training config (less AFTER_ROUND0)."""
        try:
            plan = schedule(Namespace(config=ab.config, preset=v.preset,
                                      **(ab.pipeline | v.overlay.get("pipeline", {}) | protocol)))  # fmt: skip
            overrides = merge(parse_set(list(ab.set)), {k: x for k, x in v.overlay.items() if k != "pipeline"})
            overrides = merge(overrides, _scaled(ab.config, v.preset, overrides, ab.iteration_scale))
            cfg = load_config(ab.config, v.preset, overrides)
            _builds(cfg)
            first = asdict(cfg)
        except (ValueError, OSError) as e:
            raise ValueError(f"{path}: variant {v.name}: {e}") from None
        return plan, overrides, {k: x for k, x in first.items() if k not in AFTER_ROUND0}

    based = {p: built(Variant(p, p, p, {})) for p in (ab.paper, ab.default)}
    bases = {p: b[2] for p, b in based.items()}
    found, moot = [], []
    collections: dict[int, Row] = {}
    for v in variants(ab, path):
        plan, overrides, first = built(v)
        if ab.protocol == "round0" and v.overlay and first == bases[v.preset]:
            moot.append(v)
            continue
        for seed in ab.seeds:
            row = Row(config=ab.config, yaw=ab.yaw, preset=v.preset, out=out / "cells" / v.name / f"seed{seed}",
                      schedule=plan, overrides=overrides | {"seed": seed}, seed=seed, scenarios=evaluations,
                      command=f"flyhil ablate {path} (variant {v.name}, seed {seed})", workers=cores,
                      address=IN_CLUSTER)  # fmt: skip
            try:
                todo = [Step(s.name, s.after, s.cpus, s.gpus) for s in stages(row) if s.name != "evaluate"]
            except (ValueError, OSError) as e:
                raise ValueError(f"{path}: variant {v.name}: {e}") from None
            if ab.protocol == "round0":
                todo = [s for s in todo if s.name != "collect_pid"]
                if seed not in collections:
                    collections[seed] = replace(
                        row,
                        out=out / "data" / f"seed{seed}",
                        overrides={"seed": seed},
                        command=f"flyhil ablate {path} (shared collection, seed {seed})",
                    )
                shared = collections[seed].schedule
                if any(getattr(plan, k) != getattr(shared, k) for k in COLLECTION):
                    raise ValueError(f"{path}: variant {v.name} changes the PID collection ({', '.join(COLLECTION)}),"
                                     " which the round0 protocol shares: run it with protocol = 'full'")  # fmt: skip
            phase = None
            if ab.protocol == "round0":
                phase = ModelPhase(collections[seed].out / "model_phase", ab.config, ab.default,
                                   based[ab.default][1] | {"seed": seed})  # fmt: skip
                key = model_phase_key(phase.train_config())
                if key is None or model_phase_key(load_config(row.config, row.preset, row.overrides)) != key:
                    phase = None
            found.append(Cell(v, seed, row, tuple(todo), ab.protocol, ab.evaluations, phase))
    for cell in found:
        _check_record(cell, path)
    return found, collections, moot


def _identity(cell: Cell) -> dict:
    """What a finished cell must have been run with for its record to stand."""
    row = cell.row
    return {"protocol": cell.protocol, "preset": row.preset, "overlay": cell.variant.overlay,
            "train_config": asdict(load_config(row.config, row.preset, row.overrides)),
            "schedule": asdict(row.schedule), "evaluations": {g: [Path(f).name for f in fs]
                                                              for g, fs in cell.evaluations.items()}}  # fmt: skip


def _check_record(cell: Cell, where: Path) -> None:
    if not cell.record.exists():
        return
    record = json.loads(cell.record.read_text())
    now = json.loads(json.dumps(_identity(cell)))
    if {k: record.get(k) for k in now} != now:
        raise ValueError(f"{where}: {cell.record} was run with another config, schedule or evaluation: remove "
                         f"{cell.row.out} to run it again")  # fmt: skip


def fly_cell(cell: Cell, *after: dict, submitted: float | None = None) -> dict:
    """The cell's controller (the round the pipeline chose, round 0 under round0) flown by its policy alone on
    every evaluation file, each into flights_<stem>.csv; then cell.json, which marks the cell done, with when
    the cell was handed to Ray (`submitted`, Unix time) and when it finished. A Ray task (`after`: the results
    of the stages it reads, only to be waited for); its output goes to logs/fly.log."""
    from harness.evaluate import plan, run_all
    from harness.report import write_csv
    from harness.scenarios import load_scenario

    row = cell.row
    log = row.out / "logs" / "fly.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    chosen = chosen_round(row, row.schedule.rounds)
    controller = row.out / f"train_r{chosen}" / "controller.pt"
    _, _, trim, relative = POLICY_ALONE
    with log.open("a") as fh, redirect_stdout(fh), redirect_stderr(fh):
        for path in row.scenarios:
            jobs = plan(load_scenario(path), [f"yaw_{row.yaw}"], [row.config], str(controller), 1, row.seed, None)
            results = run_all([replace(j, trim=trim, relative_position=relative) for j in jobs], row.workers,
                              row.address)  # fmt: skip
            write_csv(results, row.out / f"flights_{Path(path).stem}.csv")
    fly_s = time.perf_counter() - t0
    stages_s = Stages(row.out / "stages.json").done
    body = _identity(cell) | {"variant": cell.variant.name, "label": cell.variant.label, "seed": cell.seed,
                              "departure": cell.variant.departure, "round": chosen, "code_version": code_version(),
                              "train_code_versions": training_versions(row.out),
                              "model_phase_from": model_phase_from(row.out),
                              "stages_s": stages_s, "fly_s": round(fly_s, 1),
                              "wall_s": round(sum(stages_s.values()) + fly_s, 1), "submitted_at": submitted,
                              "finished_at": time.time()}  # fmt: skip
    atomic_write(cell.record, lambda fh: fh.write(json.dumps(body, indent=1).encode()))
    return body


def training_versions(out: Path) -> list[str]:
    """The code versions that trained a cell's rounds, in order, from their logs (each run's first line and every
    resumption); 'unknown' for a log written before the logs named their code."""
    versions: list[str] = []
    for log in sorted(out.glob("train_r*/train_log.jsonl"), key=lambda p: int(p.parent.name[len("train_r") :])):
        lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        first = lines[0].get("code_version", "unknown") if lines else "unknown"
        for v in [first, *(x["resumed_at"] for x in lines if "resumed_at" in x)]:
            if v not in versions:
                versions.append(v)
    return versions


def model_phase_from(out: Path) -> str | None:
    """The shared model phase the cell's round-0 training began from (its log's first line), if any."""
    log = out / "train_r0" / "train_log.jsonl"
    first = log.read_text().split("\n", 1)[0] if log.exists() else ""
    return json.loads(first).get("model_phase_from") if first else None


def train_model_phase(phase: ModelPhase, data: Path, *after: dict) -> float:
    """A seed's shared model phase, as a Ray task after its collection (`after`), timed in the collection's
    stages.json beside it; output to logs/model_phase.log there. Returns its seconds."""
    from harness.pipeline import Stage

    folder = phase.out.parent
    log = folder / "logs" / "model_phase.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    stage = Stage("model_phase", ("collect_pid",), lambda: train(phase.train_config(), data, phase.out))
    with log.open("a") as fh, redirect_stdout(fh), redirect_stderr(fh):
        Stages(folder / "stages.json").run(stage)
    return Stages(folder / "stages.json").done["model_phase"]


def begin_from_model_phase(cell: Cell, *after: Any) -> None:
    """A Ray task after the seed's shared model phase (`after`): the cell's round-0 training set to go on from
    its end (learner/training/train.py, `adopt_model_phase`)."""
    assert cell.model_phase is not None
    cfg = load_config(cell.row.config, cell.row.preset, cell.row.overrides)
    adopt_model_phase(cfg, cell.model_phase.out, cell.row.out / "train_r0")


def _link_data(cell: Cell, shared: Row) -> None:
    """A round0 cell reads the shared collection's episodes through its own data/ (pipeline.stages' path)."""
    link, target = cell.row.out / "data", shared.out / "data"
    cell.row.out.mkdir(parents=True, exist_ok=True)
    relative = Path(os.path.relpath(target, cell.row.out))
    if link.is_symlink() and Path(os.readlink(link)) == relative:
        return
    if link.exists() or link.is_symlink():
        raise ValueError(f"{link} is not the shared collection's episodes ({target}): remove {cell.row.out}")
    link.symlink_to(relative, target_is_directory=True)


def _options(stage: Stage | Step, name: str) -> dict:
    return {"num_cpus": stage.cpus, "num_gpus": stage.gpus, "name": name}


def run_cells(todo: list[Cell], collections: dict[int, Row], address: str | None, cores: int, done: int,
              finished: Callable[[], Any] = lambda: None, say: Callable[[str], Any] = tqdm.write) -> dict:  # fmt: skip
    """The cells on Ray: each stage a task that takes the results of those it reads as arguments, so Ray starts
    it once they are done; each cell's flights after its last stage. As many cells at a time as the cluster has
    CPUs, first those a stopped run left trained and not flown (minutes each), then the rest in the file's
    order: a cell's flights then go before later cells' trainings, so that a stopped run leaves finished cells
    rather than many trained ones not yet flown. `finished()` after each cell done; `say` each cell's end, a
    line. Returns the failures, by cell."""
    connect(address or os.environ.get("RAY_ADDRESS"), cores)
    import ray

    stage_task, fly_task = ray.remote(run_stage), ray.remote(fly_cell)
    phase_task, begin_task = ray.remote(train_model_phase), ray.remote(begin_from_model_phase)
    shared, phases = {}, {}
    for seed, row in collections.items():
        if any(c.seed == seed for c in todo):
            (collect,) = [s for s in stages(row) if s.name == "collect_pid"]
            shared[seed] = stage_task.options(**_options(collect, f"data/seed{seed}/collect_pid")).remote(
                row, "collect_pid"
            )
        if phase := next((c.model_phase for c in todo if c.seed == seed and c.model_phase and not c.begun), None):
            threads = phase.train_config().threads
            phases[seed] = phase_task.options(num_cpus=threads, name=f"data/seed{seed}/model_phase").remote(
                phase, row.out / "data", shared[seed]
            )
    pending: dict[Any, Cell] = {}

    def submit(cell: Cell) -> None:
        refs: dict[str, Any] = {}
        if cell.protocol == "round0":
            _link_data(cell, collections[cell.seed])
            refs["collect_pid"] = shared[cell.seed]
            if cell.model_phase and not cell.begun:  # its training's first stage waits for this
                name = f"{cell.variant.name}/seed{cell.seed}/begin_from_model_phase"
                refs["collect_pid"] = begin_task.options(name=name).remote(cell, phases[cell.seed])
        for stage in cell.steps:
            name = f"{cell.variant.name}/seed{cell.seed}/{stage.name}"
            waits = [refs[d] for d in stage.after]
            refs[stage.name] = stage_task.options(**_options(stage, name)).remote(cell.row, stage.name, *waits)
        fly = fly_task.options(num_cpus=1, name=f"{cell.variant.name}/seed{cell.seed}/fly")
        pending[fly.remote(cell, refs[cell.steps[-1].name], submitted=time.time())] = cell

    waiting = sorted(todo, key=lambda c: not c.trained)  # stable: the file's order within each part
    slots = max(1, int(ray.cluster_resources().get("CPU", cores)))
    failed = {}
    with tqdm(total=len(todo) + done, initial=done, desc="ablation cells", unit="cell") as bar:
        shown = ""
        while waiting or pending:
            while waiting and len(pending) < slots:
                submit(waiting.pop(0))
            if (running := ", ".join(f"{c.variant.name}/seed{c.seed}" for c in pending.values())) != shown:
                shown = running
                bar.set_postfix_str(f"running {running}")
            # A timeout, so that a Ctrl-C is taken between waits and not only when a cell ends (hours).
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
            for ref in ready:
                cell = pending.pop(ref)
                where = f"{cell.variant.name} seed {cell.seed}"
                try:
                    body = ray.get(ref)
                except ray.exceptions.RayError as e:
                    cause = getattr(e, "cause", None) or e
                    failed[where] = f"{type(cause).__name__}: {str(cause).strip().splitlines()[-1]}"
                    say(f"{where}: failed ({failed[where]})")
                    continue
                say(f"{where}: done ({body['wall_s'] / 60:.1f} min)")
                bar.update(1)
                finished()
    return failed


def _kept(name: str) -> bool:
    """Whether GITIGNORE lets a file of this name into a commit."""
    return any(fnmatch.fnmatchcase(name, k[1:]) for k in GITIGNORE.splitlines() if k.startswith("!") and k != "!*/")


def export(out: Path, dest: Path) -> int:
    """Copy into `dest` what a commit of `out` keeps (GITIGNORE), of the finished cells only (those with a
    cell.json: a running cell's logs change), each file written whole and renamed, and only where it differs:
    a folder in a checkout that a long run can be committed from at any time. The cells' records go first and
    the table last, so that the table never counts a cell the folder lacks. Returns how many were copied."""
    found = []
    for root, dirs, names in os.walk(out):  # links (a round0 cell's data/) are not followed
        rel = Path(root).relative_to(out)
        if (
            rel.parts[:1] == ("cells",)
            and len(rel.parts) >= 3
            and not (out / Path(*rel.parts[:3]) / "cell.json").exists()
        ):
            dirs.clear()
            continue
        found += [rel / n for n in names if _kept(n) and n != ".gitignore" and not (out / rel / n).is_symlink()]
    copied = 0
    for rel in sorted(found, key=lambda r: len(r.parts) == 1):  # the folder's own files (the table) last
        body, target = (out / rel).read_bytes(), dest / rel
        if not target.is_file() or target.read_bytes() != body:
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(target, lambda fh, body=body: fh.write(body))
            copied += 1
    if not (dest / ".gitignore").is_file() or (dest / ".gitignore").read_text() != GITIGNORE:
        atomic_write(dest / ".gitignore", lambda fh: fh.write(GITIGNORE.encode()))
    return copied


def _check_export(out: Path, dest: Path | None) -> None:
    if dest is None:
        return
    if dest.resolve() == out.resolve() or out.resolve() in dest.resolve().parents:
        raise ValueError(f"--export {dest}: must be a folder outside the ablation's folder {out}")
    check_out_dir(dest, "--export")


def run(path: Path, out: Path, address: str | None, cores: int, table_only: bool = False,
        export_to: Path | None = None) -> Path:  # fmt: skip
    """The ablation of file `path` into folder `out` on Ray (a local Ray of `cores` CPUs without an address):
    the cells not yet done, then the table, also when the run is interrupted; returns the table's path.
    `table_only`: the table of the cells done so far, running nothing. Both bring the folder's .gitignore up to
    date, so that a folder made by older code commits what today's table reads. `export_to`: after each
    finished cell, the table is rewritten and the folder's committable records are copied there (`export`)."""
    ab = load_ablation(path)
    check_out_dir(out)
    _check_export(out, export_to)
    started = time.perf_counter()
    run_index = len(json.loads((out / "ablation.json").read_text())["runs"]) if (out / "ablation.json").exists() else 0
    found, collections, moot = cells(ab, path, out, cores)
    atomic_write(out / ".gitignore", lambda fh: fh.write(GITIGNORE.encode()))

    def say(line: str) -> None:
        """A line on the terminal and, for a run, in OUT/ablate.log: the run's log, kept in a commit."""
        tqdm.write(line)
        if not table_only:
            with (out / "ablate.log").open("a") as fh:  # a kill leaves at most its last line cut
                fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} UTC {line}\n")

    def tabled(ended: bool = False) -> Path:
        if not table_only:  # the run's time so far: a run killed (-9) is counted to its last finished cell
            record_run(out, path, address, cores, time.perf_counter() - started, run_index, ended)
        table = write_table(out, ab, path, found, collections, moot)
        if export_to is not None:
            try:  # a full disk there must not stop the run: the run's own folder has it all
                tqdm.write(f"exported {export(out, export_to)} changed file(s) to {export_to}")
            except OSError as e:
                say(f"--export {export_to}: not exported ({e})")
        return table

    if table_only:
        return tabled()
    atomic_write(out / "ablation.toml", lambda fh: fh.write(path.read_bytes()))
    todo = [c for c in found if not c.record.exists()]
    say(f"flyhil ablate {path} at {code_version()}: {len(todo)} of {len(found)} cells to run, {cores} CPUs")
    record_run(out, path, address, cores, 0.0, run_index, ended=False)
    try:
        failed = run_cells(todo, collections, address, cores, len(found) - len(todo), tabled, say) if todo else {}
    finally:  # an interrupted run keeps its compute and the table of the cells it finished
        say(f"run ended after {(time.perf_counter() - started) / 3600:.2f} h")
        table = tabled(ended=True)
    if failed:
        raise ValueError(f"{len(failed)} cell(s) failed, logs in {out}/cells/<variant>/seed<N>/logs/: "
                         + "; ".join(f"{k}: {v}" for k, v in failed.items()))  # fmt: skip
    return table


def record_run(out: Path, path: Path, address: str | None, cores: int, wall: float, index: int, ended: bool) -> None:
    """OUT/ablation.json: every run of the ablation, with its wall time, where it ran and the code version; run
    `index`'s entry written (again) with its time so far, and whether it has ended (a killed run has not)."""
    record = out / "ablation.json"
    runs = json.loads(record.read_text())["runs"] if record.exists() else []
    where = address or os.environ.get("RAY_ADDRESS") or "local"
    runs[index : index + 1] = [{"wall_s": round(wall, 1), "ended": ended, "address": where, "cores": cores,
                                "code_version": code_version()}]  # fmt: skip
    body = {"ablation": str(path), "runs": runs}
    atomic_write(record, lambda fh: fh.write(json.dumps(body, indent=1).encode()))


def _mean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def seed_figures(cell: Cell, files: tuple[str, ...]) -> dict[str, float]:
    """One seed's figures on a group of evaluation files, as flyhil evaluate's report computes them: the success
    rate over all flights, time to success and final position error over the successful ones, wall hits."""
    flights = [f for p in files for f in read_flights(cell.row.out / f"flights_{Path(p).stem}.csv",
                                                        f"yaw_{cell.row.yaw}", cell.row.config)]  # fmt: skip
    ok = [f for f in flights if f.success]
    return {"success": 100 * len(ok) / len(flights), "time": _mean([f.time_to_success_s for f in ok]),
            "error": _mean([f.final_position_error_cm for f in ok]), "walls": sum(f.hit_wall for f in flights),
            "flights": len(flights)}  # fmt: skip


def difference(base: list[float], variant: list[float]) -> tuple[float, float]:
    """mean(variant) - mean(base) across training seeds, and the seed-to-seed spread it is read against:
    sqrt(sd_base^2 + sd_variant^2), the population sds of the finite values (NaN where either has none)."""
    b, v = [x for x in base if math.isfinite(x)], [x for x in variant if math.isfinite(x)]
    if not b or not v:
        return math.nan, math.nan
    return statistics.fmean(v) - statistics.fmean(b), math.hypot(statistics.pstdev(b), statistics.pstdev(v))


def reading(benefit: float, spread: float) -> str:
    """What a benefit (better when positive) says against the spread of the seeds."""
    if not math.isfinite(benefit):
        return "–"
    if abs(benefit) <= spread:
        return "within the spread"
    return "helps" if benefit > 0 else "hurts"


def verdicts(ab: Ablation, found: list[Cell]) -> list[dict]:
    """Each departure's benefit over all of the table's flights, against the spread across training seeds: for
    `default − D`, what the default preset loses without D; for `paper + D`, what the paper preset gains with
    it (success rate in points, final position error in cm, each positive where D is better). A variant of
    the file's own is read as a change to its base. Only seeds finished in both rows count."""
    files = tuple(f for fs in ab.evaluations.values() for f in fs)
    per_seed = {(c.variant.name, c.seed): seed_figures(c, files) for c in found if c.record.exists()}
    rows = []
    for v in {c.variant.name: c.variant for c in found}.values():
        if v.against is None:
            continue
        seeds = [s for s in ab.seeds if (v.name, s) in per_seed and (v.against, s) in per_seed]
        if not seeds:
            continue
        sign = -1.0 if v.sign == "-" else 1.0  # removing D: its benefit is what the variant lost
        row = v.worth_row() | {"seeds": len(seeds)}
        for key, better in (("success", 1.0), ("error", -1.0)):
            d, spread = difference(
                [per_seed[v.against, s][key] for s in seeds], [per_seed[v.name, s][key] for s in seeds]
            )
            row[f"{key}_benefit"], row[f"{key}_spread"] = sign * better * d, spread
            # One seed has no spread to read a difference against.
            row[f"{key}_reading"] = reading(sign * better * d, spread) if len(seeds) > 1 else "one seed: no reading"
        rows.append(row)
    return rows


def in_one_line(read: list[dict]) -> str:
    """The verdicts' reading in a line: which variants help or hurt beyond the spread, on success and on the
    final position, and how many could not be read yet."""
    unread = sum(r["seeds"] < 2 for r in read)
    parts = []
    for key, measure, unit, d in MEASURES:
        found = {}
        for word in ("helps", "hurts"):
            hits = [r for r in read if r[f"{key}_reading"] == word]
            found[word] = "; ".join(f"{r['variant']} ({worth_text(r[f'{key}_benefit'], r[f'{key}_spread'], d)} "
                                    f"{unit})" for r in hits) or "none"  # fmt: skip
        within = sum(r[f"{key}_reading"] == "within the spread" for r in read)
        parts.append(f"on {measure}, helps: {found['helps']}, hurts: {found['hurts']}, {within} within the spread")
    one = f" ({unread} on one seed: not read)" if unread else ""
    return f"In one line, over the {len(read)} variants with seeds done in both rows{one}: " + "; ".join(parts) + "."


def table_rows(ab: Ablation, found: list[Cell], collections: dict[int, Row]) -> list[dict]:
    """One row per variant: mean ± sd across its finished seeds of each group's figures, and its compute."""
    shared_s = {s: Stages(r.out / "stages.json").done.get("collect_pid", 0.0) for s, r in collections.items()}
    out = []
    for name in dict.fromkeys(c.variant.name for c in found):
        mine = [c for c in found if c.variant.name == name]
        finished = [c for c in mine if c.record.exists()]
        records = [json.loads(c.record.read_text()) for c in finished]
        first = records[0]["train_config"] if records else None
        row: dict[str, Any] = {"variant": name, "label": mine[0].variant.label,
                               "departure": mine[0].variant.departure or "", "why": mine[0].variant.why or "",
                               "overlay": json.dumps(mine[0].variant.overlay, sort_keys=True),
                               "seeds": f"{len(finished)}/{len(mine)}"}  # fmt: skip
        row["iterations"] = (" / ".join(str(first[k]) for k in ("iterations", "agent_start", "agent_iterations"))
                             if first else "")  # fmt: skip
        for group, files in ab.evaluations.items():
            figures = [seed_figures(c, files) for c in finished]
            digits = {"success": 0, "time": 2, "error": 2, "walls": 1}
            for k, d in digits.items():
                row[f"{group}_{k}"] = mean_std([f[k] for f in figures], d) if figures else "–"
            row[f"{group}_flights"] = figures[0]["flights"] if figures else 0
            row[f"{group}_per_seed"] = "; ".join(
                f"{c.seed}: {f['success']:.0f}%, {f['error']:.2f} cm, {f['walls']} walls".replace("nan cm", "– cm")
                for c, f in zip(finished, figures, strict=True)
            )
        walls = [r["wall_s"] for r in records]
        row["cell_minutes"] = mean_std([w / 60 for w in walls], 1) if walls else "–"
        row["shared_collection_minutes"] = (round(sum(shared_s.get(c.seed, 0.0) for c in finished) / 60, 1)
                                            if ab.protocol == "round0" else 0)  # fmt: skip
        row["compute_minutes"] = round(sum(walls) / 60, 1)
        out.append(row)
    return out


WORTH = ("name", "variant", "departure", "with", "direction", "against", "seeds", "success_benefit", "success_spread",
         "success_reading", "error_benefit", "error_spread", "error_reading")  # fmt: skip


def write_worth(out: Path, read: list[dict], found: list[Cell], moot: list[Variant]) -> None:
    """OUT/worth.csv: each variant's benefit and reading (`verdicts`), then those with no seed done in both rows
    and the moot ones, for a reader of many ablations (`flyhil results`: RESULTS.md and the departures table's
    measured column)."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=WORTH, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(read)
    done = {r["name"] for r in read}
    pending = [v for v in {c.variant.name: c.variant for c in found}.values() if v.against and v.name not in done]
    for v, word in [(v, PENDING) for v in pending] + [(v, MOOT) for v in moot]:
        writer.writerow(v.worth_row() | {"seeds": 0, "success_reading": word, "error_reading": word})
    atomic_write(out / "worth.csv", lambda fh: fh.write(text.getvalue().encode()))


def write_table(out: Path, ab: Ablation, path: Path, found: list[Cell], collections: dict[int, Row],
                moot: list[Variant]) -> Path:  # fmt: skip
    """OUT/table.csv, OUT/table.md and OUT/worth.csv: the rows finished so far (a row says how many of its seeds
    are done), and what each departure is worth."""
    rows = table_rows(ab, found, collections)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out / "table.csv", lambda fh: fh.write(text.getvalue().encode()))
    shared = {s: Stages(r.out / "stages.json").done.get("collect_pid") for s, r in collections.items()}
    phases = {s: v for s, r in collections.items() if (v := Stages(r.out / "stages.json").done.get("model_phase"))}
    total = sum(r["compute_minutes"] for r in rows) + sum(v or 0 for v in (*shared.values(), *phases.values())) / 60
    collected = ", ".join(f"seed {s} took {v / 60:.1f} min" for s, v in shared.items() if v)
    protocol = {
        "full": "`full`: each cell the whole pipeline of `flyhil reproduce` (its own PID collection, "
        f"{found[0].row.schedule.rounds} learnt rounds, selection), its chosen round flown",
        "round0": "`round0`: one PID collection per training seed, shared by every variant "
        f"({found[0].row.schedule.pid_minutes:g} minutes of flight; {collected or 'none run yet'}), each variant "
        "trained round 0 only on it and flown; no learnt rounds, no selection",
    }[ab.protocol]
    scale = f", iteration counts scaled by {ab.iteration_scale:g}" if ab.iteration_scale != 1 else ""
    runs = json.loads((out / "ablation.json").read_text())["runs"] if (out / "ablation.json").exists() else []
    cut = sum(r.get("ended") is False for r in runs)
    ran = (f"The {len(runs)} run(s) of `flyhil ablate` so far took {sum(r['wall_s'] for r in runs) / 3600:.1f} h of "
           "wall time, each on its cores (`ablation.json`)" + (f"; {cut} of them stopped or still going, each counted "
           "to its last finished cell" if cut else "") + ".") if runs else ""  # fmt: skip
    files = "; ".join(f"{g}: {', '.join(f'`{f}`' for f in fs)}" for g, fs in ab.evaluations.items())
    lines = [f"# Ablation: {path.stem}", "",
             f"`flyhil ablate {shlex.quote(str(path))}`: {CONFIG_NAMES.get(ab.config, ab.config)}, "
             f"{SETTING_TITLES.get(f'yaw_{ab.yaw}', ab.yaw)}; paper preset `{ab.paper}`, default preset "
             f"`{ab.default}`; training seeds {', '.join(map(str, ab.seeds))}.", "",
             f"Protocol {protocol}{scale}. Iterations: model iterations / the agent's first interleaved one / "
             "controller iterations on the frozen model, as each cell ran them.", "",
             f"Each seed's controller flown by its policy alone (no goal trim, no measured position) on {files}. "
             "Success rate over all of a group's flights, time to success [s] and final position error [cm] over "
             "the successful ones, wall hits per seed: each as mean ± sd (population) across the seeds done; "
             "each seed's own in `table.csv`.", "",
             f"Compute: {total:.0f} minutes in all so far, the wall times of the cells' stages and flights and of "
             "the shared collections and model phases summed (each stage's tasks on the cores it was given; a "
             f"stage resumed after a stop counts its last run only). {ran} Cell: one cell's wall time, mean ± sd "
             "across its seeds.", ""]  # fmt: skip
    flown: dict[str, int] = {}
    trained: dict[str, int] = {}
    walls, adopted = [], 0
    for c in found:
        if c.record.exists():
            record = json.loads(c.record.read_text())
            adopted += bool(record.get("model_phase_from"))
            flown[record["code_version"]] = flown.get(record["code_version"], 0) + 1
            for v in record.get("train_code_versions", ["unknown"]):
                trained[v] = trained.get(v, 0) + 1
            walls.append(record["wall_s"] / 60)
    if flown:
        counts = [", ".join(f"`{k}` ({n})" for k, n in d.items()) for d in (flown, trained)]
        lines += [f"Cells flown at {counts[0]}; trained at {counts[1]} (a resumed training counts at each).", ""]
    if adopted:
        took = ", ".join(f"seed {s} took {v / 60:.1f} min" for s, v in phases.items())
        lines += [f"{adopted} of the {len(walls)} finished cells began their training where their seed's shared "
                  f"model phase ended (`data/seed<N>/model_phase`: the `{ab.default}` preset's model phase, "
                  f"{took or 'not timed'}), as their model phase is the same to the bit (`model_phase_key`): their "
                  "Cell time leaves it out, the total counts it once.", ""]  # fmt: skip
    if left := len(found) - len(walls):
        at = ""
        if walls:
            mean, cores = sum(walls) / len(walls), runs[-1]["cores"] if runs else 1
            at = (f": at the mean cell time so far, {mean:.0f} min, about {left * mean / 60:.1f} h of cell time, "
                  f"{left * mean / 60 / cores:.1f} h with {cores} side by side as in the last run")  # fmt: skip
        lines += [f"Still to run: {left} of {len(found)} cells{at}.", ""]
    groups = list(ab.evaluations)
    head = (
        "| Variant | Seeds | Iterations | "
        + " | ".join(f"{g}: success [%] | {g}: time [s] | {g}: position [cm] | {g}: wall hits" for g in groups)
        + " | Cell [min] |"
    )
    lines += [head, "|" + "---|" * (4 + 4 * len(groups))]
    for r in rows:
        figures = " | ".join(f"{r[f'{g}_success']} | {r[f'{g}_time']} | {r[f'{g}_error']} | {r[f'{g}_walls']}"
                             for g in groups)  # fmt: skip
        lines.append(f"| {md_cell(r['label'])} | {r['seeds']} | {r['iterations']} | {figures} | {r['cell_minutes']} |")
    grouped = {r["label"]: r["why"] for r in rows if r["why"]}
    if grouped:
        lines += ["", "Departures that cannot work apart, run together:", ""]
        lines += [f"- {label}: {why}." for label, why in grouped.items()]
    if moot:
        lines += ["", "Not run under `round0` (they change nothing before round 1): "
                  + "; ".join(v.label for v in moot) + "."]  # fmt: skip
    read = verdicts(ab, found)
    write_worth(out, read, found, moot)
    if read:
        lines += ["", "## What each departure is worth", "",
                  "Over all of the table's flights, each seed's figures beside its base row's with the same seed: "
                  "the benefit of the departure (for `default − D`, what removing it cost; for `paper + D`, what "
                  "adding it gained; a variant of the file's own, what it changed), positive where the departure "
                  "is better, beside the spread across seeds, sqrt(sd_base² + sd_variant²). A benefit larger than "
                  "its spread is read as helps or hurts, a smaller one as within the spread.", "",
                  "| Variant | Against | Seeds | Success [points] | Reading | Position [cm] | Reading |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in read:
            cells_ = [worth_text(r[f"{k}_benefit"], r[f"{k}_spread"], d) if math.isfinite(r[f"{k}_benefit"])
                      else "–" for k, _, _, d in MEASURES]  # fmt: skip
            lines.append(f"| {md_cell(r['variant'])} | {r['against']} preset | {r['seeds']} | {cells_[0]} | "
                         f"{r['success_reading']} | {cells_[1]} | {r['error_reading']} |")  # fmt: skip
        lines += ["", in_one_line(read)]
    table = out / "table.md"
    atomic_write(table, lambda fh: fh.write(("\n".join(lines) + "\n").encode()))
    return table
