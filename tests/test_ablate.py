"""`flyhil ablate` and the paper's own ablation. The smoke ablation (ablations/smoke.toml) on a local Ray of 2
CPUs from file to table, its folder committable, a rerun that skips what is done; the variants follow the
departures table; a bad file is one line before any work; the two agent flags change the actor's gradient as
the paper's variants say (no gradient through the model's dynamics; no value in the objective)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_mbac import parts

from harness.ablate import (
    DOC,
    GITIGNORE,
    Ablation,
    ExplicitVariant,
    cells,
    departures,
    difference,
    in_one_line,
    load_ablation,
    reading,
    record_run,
    resolved,
    variants,
)
from harness.cli import main
from harness.results import PENDING, mean_std, read_flights
from learner.onboard.episode import load_folder
from learner.training.imagination import agent_losses
from learner.training.presets import merge, presets


def actor_grads(model, policy, value, target, start, cfg, seed: int = 1) -> list[torch.Tensor]:
    torch.manual_seed(seed)  # the same action noise in every rollout compared
    actor_loss, _, _ = agent_losses(model, policy, value, target, start, cfg, action_delay=1)
    return list(torch.autograd.grad(actor_loss, list(policy.parameters())))


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_without_the_model_gradient_the_actor_learns_as_if_the_imagined_states_were_data():
    """model_gradient False gives the gradient of the same rollout with every imagined state a constant: the
    model is a data source only. The actions' own terms (the reward's action cost, the value's committed
    actions) still teach the policy."""
    model, policy, value, target, start, cfg = parts(horizon=4)
    through = actor_grads(model, policy, value, target, start, cfg)
    cut = actor_grads(model, policy, value, target, start, cfg.__class__(**{**cfg.__dict__, "model_gradient": False}))
    # The same rollout with the transition's outputs replaced by their values, detached.
    step, states = model.filter.prior_step, []

    def as_data(*args, **kwargs):
        states.append(tuple(x.detach() for x in step(*args, **kwargs)))
        return states[-1]

    model.filter.prior_step = as_data
    assert same(actor_grads(model, policy, value, target, start, cfg), cut)
    assert len(states) == cfg.horizon
    assert not same(through, cut)  # the flag changes the gradient ...
    assert any(g.abs().sum() > 0 for g in cut)  # ... and leaves one


def test_without_a_critic_the_actor_objective_reads_no_value():
    model, policy, value, target, start, cfg = parts(horizon=4)
    no_critic = cfg.__class__(**{**cfg.__dict__, "critic": False})
    before = {True: actor_grads(model, policy, value, target, start, cfg),
              False: actor_grads(model, policy, value, target, start, no_critic)}  # fmt: skip
    torch.manual_seed(7)
    with torch.no_grad():
        for p in value.parameters():
            p.add_(torch.randn_like(p))
    assert same(actor_grads(model, policy, value, target, start, no_critic), before[False])
    assert not same(actor_grads(model, policy, value, target, start, cfg), before[True])
    torch.manual_seed(1)
    actor_loss, critic_loss, _ = agent_losses(model, policy, value, target, start, no_critic, action_delay=1)
    assert all(g is None for g in torch.autograd.grad(actor_loss, list(value.parameters()), allow_unused=True))
    assert critic_loss.requires_grad  # the critic still trains beside it


# --- flyhil ablate ---------------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "ablations" / "smoke.toml"
ENV = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # a local Ray, whatever the shell says
FLIGHT_COLUMNS = ("pair", "seed", "success", "time_to_success_s", "final_position_error_cm", "hit_wall")


def ablate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", "ablate", *args], capture_output=True, text=True,
                          timeout=900, cwd=ROOT, env=ENV)  # fmt: skip


def flights(path: Path) -> list[tuple]:
    with path.open(newline="") as fh:
        return [tuple(r[c] for c in FLIGHT_COLUMNS) for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ablate") / "smoke"
    run = ablate(str(SMOKE), "--cpus", "2", "--out", str(out), "--export", str(out.parent / "export"))
    assert run.returncode == 0, run.stderr[-3000:]
    (out.parent / "stdout.txt").write_text(run.stdout)
    log = (out / "ablate.log").read_text().splitlines()  # the run's log: its start, each cell's end, its end
    assert "ablations/smoke.toml at " in log[0] and log[0].endswith(": 4 of 4 cells to run, 2 CPUs")
    assert sorted(line.split(" UTC ")[1].split(":")[0] for line in log[1:-1]) == [
        "default seed 0",
        "default seed 1",
        "default-agent.gamma seed 0",
        "default-agent.gamma seed 1",
    ]
    assert re.search(r"UTC run ended after \d+\.\d\d h$", log[-1])
    assert "running default/seed0, default/seed1" in run.stderr  # the progress bar names the cells running
    return out


def test_the_smoke_ablation_trains_every_variant_and_seed_on_one_collection_per_seed_and_tables_them(smoke):
    cells = sorted(p.relative_to(smoke).as_posix() for p in smoke.glob("cells/*/seed*"))
    assert cells == ["cells/default-agent.gamma/seed0", "cells/default-agent.gamma/seed1", "cells/default/seed0",
                     "cells/default/seed1"]  # fmt: skip
    records = {c: json.loads((smoke / c / "cell.json").read_text()) for c in cells}
    for c, r in records.items():
        # tiny = harness + small: gamma 0.9; removing the departure gives the paper's 0.95. Counts scaled by 1/4.
        assert r["train_config"]["agent"]["gamma"] == (0.95 if "gamma" in c else 0.9)
        assert (r["train_config"]["iterations"], r["train_config"]["agent_iterations"]) == (15, 5)
        assert r["train_config"]["seed"] == int(c[-1]) and r["round"] == 0 and r["code_version"] != "unknown"
        assert r["train_code_versions"] == [r["code_version"]]  # trained in one go by the code that flew it
        assert list(r["stages_s"]) == ["train_r0"] and r["wall_s"] >= r["fly_s"] > 0
        assert r["model_phase_from"] == f"../../../../data/seed{r['seed']}/model_phase"  # from train_r0
    # Two cells at a time on 2 CPUs, in the file's order: each later cell handed to Ray when an earlier one ended.
    spans = [(records[c]["submitted_at"], records[c]["finished_at"]) for c in cells]
    assert max(sum(a <= t < b for a, b in spans) for t, _ in spans) <= 2
    first = [records[f"cells/default/seed{s}"]["finished_at"] for s in (0, 1)]
    assert all(records[f"cells/default-agent.gamma/seed{s}"]["submitted_at"] >= min(first) for s in (0, 1))
    # round0: both variants of a seed read the same episodes, and the two seeds collected different ones.
    for seed in (0, 1):
        shared = {(smoke / "cells" / v / f"seed{seed}" / "data").resolve() for v in ("default", "default-agent.gamma")}
        assert shared == {(smoke / "data" / f"seed{seed}" / "data").resolve()}
    a, b = (load_folder(smoke / "data" / s / "data") for s in ("seed0", "seed1"))
    assert not np.array_equal(a[0].position, b[0].position)
    # Each seed's cells began where its one model phase ended: their logs share its lines, and its time is its own.
    for seed in (0, 1):
        assert json.loads((smoke / "data" / f"seed{seed}" / "stages.json").read_text()).keys() == {
            "collect_pid", "model_phase"}  # fmt: skip
        logs = [(smoke / "cells" / v / f"seed{seed}" / "train_r0" / "train_log.jsonl").read_text().splitlines()
                for v in ("default", "default-agent.gamma")]  # fmt: skip
        phase = (smoke / "data" / f"seed{seed}" / "model_phase" / "train_log.jsonl").read_text().splitlines()
        assert logs[0][1 : len(phase)] == logs[1][1 : len(phase)] == phase[1:]
    md = (smoke / "table.md").read_text()
    assert "Still to run" not in md  # every cell done
    (run,) = json.loads((smoke / "ablation.json").read_text())["runs"]
    assert (
        run["ended"] is True
        and f"The 1 run(s) of `flyhil ablate` so far took {run['wall_s'] / 3600:.1f} h of "
        "wall time, each on its cores (`ablation.json`)."
        in md
    )
    with (smoke / "table.csv").open(newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [t["variant"] for t in table] == ["default", "default-agent.gamma"]
    rates = {}
    for t in table:
        per_seed = []
        for seed in (0, 1):
            fs = read_flights(smoke / "cells" / t["variant"] / f"seed{seed}" / "flights_smoke-pair.csv", "yaw_off",
                              "mocapvel")  # fmt: skip
            per_seed.append((100 * sum(f.success for f in fs) / len(fs), sum(f.hit_wall for f in fs)))
        rates[t["variant"]] = [s for s, _ in per_seed]
        assert t["seeds"] == "2/2" and t["smoke_success"] == mean_std([s for s, _ in per_seed], 0)
        assert t["smoke_walls"] == mean_std([w for _, w in per_seed], 1)
        walls = [records[f"cells/{t['variant']}/seed{s}"]["wall_s"] for s in (0, 1)]
        assert float(t["compute_minutes"]) == round(sum(walls) / 60, 1)
    md = (smoke / "table.md").read_text()
    assert (
        "Protocol `round0`" in md and "scaled by 0.25" in md and "| default − Discount 0.9 | 2/2 | 15 / 15 / 5 |" in md
    )
    assert "4 of the 4 finished cells began their training where their seed's shared model phase ended" in md
    # The departure's worth: what removing it cost each seed, against its spread across the seeds.
    cost, spread = difference(rates["default-agent.gamma"], rates["default"])
    line = f"| default − Discount 0.9 | default preset | 2 | {cost:+.0f} ± {spread:.0f} | {reading(cost, spread)} |"
    assert "## What each departure is worth" in md and line in md
    assert md.rstrip().splitlines()[-1].startswith("In one line, over the 1 variants with seeds done in both rows")
    with (smoke / "worth.csv").open(newline="") as fh:  # the same, for `flyhil results` to read
        (worth,) = csv.DictReader(fh)
    assert (worth["name"], worth["departure"], worth["direction"], worth["against"], worth["seeds"]) == (
        "default-agent.gamma",
        "Discount 0.9",
        "-",
        "default",
        "2",
    )
    assert float(worth["success_benefit"]) == pytest.approx(cost) and worth["success_reading"] == reading(cost, spread)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 3), st.floats(-50, 50), st.floats(0, 30), st.floats(-5, 5),
                          st.floats(0, 3)), min_size=1, max_size=8))  # fmt: skip
def test_the_line_reading_names_every_variant_that_helps_or_hurts_and_counts_the_rest(rows):
    read = []
    for i, (seeds, success, s_spread, error, e_spread) in enumerate(rows):
        r = {"variant": f"v{i}", "seeds": seeds}
        for key, d, sp in (("success", success, s_spread), ("error", error, e_spread)):
            r |= {f"{key}_benefit": d, f"{key}_spread": sp}
            r[f"{key}_reading"] = reading(d, sp) if seeds > 1 else "one seed: no reading"
        read.append(r)
    line = in_one_line(read)
    on_success, on_position = line.split("; on the final position, ")
    for part, key in ((on_success, "success"), (on_position, "error")):
        for r in read:
            named = re.search(rf"\b{r['variant']} \(", part) is not None
            assert named == (r[f"{key}_reading"] in ("helps", "hurts")), (r, part)
        within = sum(r[f"{key}_reading"] == "within the spread" for r in read)
        assert f"{within} within the spread" in part
    assert (f"({sum(r['seeds'] == 1 for r in read)} on one seed" in line) == any(r["seeds"] == 1 for r in read)


@settings(max_examples=300, deadline=None)
@given(base=st.lists(st.floats(0, 100), min_size=1, max_size=5), shift=st.floats(-100, 100),
       noise=st.lists(st.floats(-5, 5), min_size=5, max_size=5))  # fmt: skip
def test_a_benefit_is_the_difference_of_the_seed_means_read_against_both_rows_spread(base, shift, noise):
    variant = [b + shift + n for b, n in zip(base, noise, strict=False)]
    d, spread = difference(base, variant)
    assert d == pytest.approx(statistics.fmean(variant) - statistics.fmean(base), abs=1e-9)
    assert spread == pytest.approx(math.hypot(statistics.pstdev(base), statistics.pstdev(variant)), abs=1e-9)
    word = reading(d, spread)
    assert word == ("within the spread" if abs(d) <= spread else "helps" if d > 0 else "hurts")
    if len(base) == 1:  # one seed has no spread: any difference reads as helps or hurts, none as within
        assert spread == 0 and (word == "within the spread") == (d == 0)
    assert difference([], variant) == pytest.approx((math.nan, math.nan), nan_ok=True)
    assert reading(math.nan, spread) == "–"


def test_a_runs_record_is_kept_as_it_goes_so_a_killed_run_counts_to_its_last_finished_cell(tmp_path):
    (tmp_path / "ablation.json").write_text(json.dumps({"ablation": "x.toml", "runs": [{"wall_s": 5.0}]}))
    for wall in (0.0, 60.0, 120.0):  # its start, then two finished cells, then a kill -9: no end written
        record_run(tmp_path, Path("x.toml"), None, 2, wall, 1, ended=False)
    runs = json.loads((tmp_path / "ablation.json").read_text())["runs"]
    assert [r["wall_s"] for r in runs] == [5.0, 120.0] and runs[1]["ended"] is False and runs[1]["cores"] == 2
    record_run(tmp_path, Path("x.toml"), None, 2, 130.0, 1, ended=True)
    assert json.loads((tmp_path / "ablation.json").read_text())["runs"][1] | {"code_version": ""} == {
        "wall_s": 130.0,
        "ended": True,
        "address": "local",
        "cores": 2,
        "code_version": "",
    }


def test_table_only_writes_the_table_of_the_finished_cells_and_runs_nothing(smoke, tmp_path):
    copy = tmp_path / "smoke"
    shutil.copytree(smoke, copy, symlinks=True)
    runs = json.loads((copy / "ablation.json").read_text())["runs"]
    (copy / "table.md").unlink()
    shutil.rmtree(copy / "cells" / "default-agent.gamma" / "seed1")  # a cell not finished
    (copy / ".gitignore").write_text("*\n!*/\n!table.md\n")  # an older allow-list, short of today's records
    run = ablate(str(SMOKE), "--table-only", "--out", str(copy))
    assert run.returncode == 0, run.stderr[-2000:]
    md = (copy / "table.md").read_text()
    assert "| default − Discount 0.9 | 1/2 |" in md and "| default preset | 2/2 |" in md
    walls = [json.loads(p.read_text())["wall_s"] / 60 for p in copy.glob("cells/*/seed*/cell.json")]
    mean = sum(walls) / len(walls)
    assert (
        f"Still to run: 1 of 4 cells: at the mean cell time so far, {mean:.0f} min, about {mean / 60:.1f} h of "
        f"cell time, {mean / 120:.1f} h with 2 side by side" in md
    )
    assert json.loads((copy / "ablation.json").read_text())["runs"] == runs  # no run recorded
    record = {"ablation": str(SMOKE), "runs": [*runs, {**runs[0], "ended": False}]}  # a second run, killed
    (copy / "ablation.json").write_text(json.dumps(record))
    assert ablate(str(SMOKE), "--table-only", "--out", str(copy)).returncode == 0
    assert (
        "; 1 of them stopped or still going, each counted to its last finished cell." in (copy / "table.md").read_text()
    )
    assert not (copy / "cells" / "default-agent.gamma" / "seed1").exists()  # and none started
    assert (copy / ".gitignore").read_text() == GITIGNORE
    (copy / "cells" / "default-agent.gamma" / "seed0" / "cell.json").unlink()  # the variant has no seed done now
    assert ablate(str(SMOKE), "--table-only", "--out", str(copy)).returncode == 0
    with (copy / "worth.csv").open(newline="") as fh:
        (worth,) = csv.DictReader(fh)
    assert worth["name"] == "default-agent.gamma" and worth["seeds"] == "0"
    assert worth["success_reading"] == worth["error_reading"] == PENDING


def committed(folder: Path) -> dict[str, bytes]:
    """What `git add` of the folder takes (its .gitignore), each file's bytes by its path."""
    if not (folder / ".git").exists():
        subprocess.run(["git", "init", "-q", str(folder)], check=True)
    added = subprocess.run(["git", "-C", str(folder), "add", "--dry-run", "."], capture_output=True, text=True,
                           check=True).stdout  # fmt: skip
    names = [line.split("'")[1] for line in added.splitlines()]
    return {n: (folder / n).read_bytes() for n in names if n != ".gitignore"}


def test_export_holds_what_a_commit_keeps_of_the_finished_cells_and_copies_only_what_changed(smoke, tmp_path):
    """The run's --export folder ends as a commit of its folder would; an export of a folder with a cell still
    running leaves that cell out; a second export copies nothing; the export remakes the same table."""
    ran = smoke.parent / "export"
    copy = tmp_path / "smoke"
    shutil.copytree(smoke, copy, symlinks=True)
    assert committed(ran) == committed(copy)  # the run's own export, after its last cell
    exported = re.findall(r"^exported (\d+) changed file\(s\)", (smoke.parent / "stdout.txt").read_text(), re.M)
    # After each of the 4 cells, and at the end: then the log, ablation.json with the run's time and the table.
    assert len(exported) == 4 + 1 and int(exported[-1]) == 3
    running = copy / "cells" / "default-agent.gamma" / "seed1"
    (running / "cell.json").unlink()  # a cell still flying: its training log is there, its record not yet
    dest = tmp_path / "docs" / "smoke"
    run = ablate(str(SMOKE), "--table-only", "--out", str(copy), "--export", str(dest))
    assert run.returncode == 0, run.stderr[-2000:]
    got = committed(dest)
    assert got == {k: v for k, v in committed(copy).items() if not k.startswith("cells/default-agent.gamma/seed1")}
    assert f"exported {len(got)} changed file(s)" in run.stdout
    assert "| default − Discount 0.9 | 1/2 |" in got["table.md"].decode()
    again = ablate(str(SMOKE), "--table-only", "--out", str(copy), "--export", str(dest))
    assert "exported 0 changed file(s)" in again.stdout
    remade = ablate(str(SMOKE), "--table-only", "--out", str(dest))
    assert remade.returncode == 0 and (dest / "table.md").read_bytes() == got["table.md"]
    inside = ablate(str(SMOKE), "--table-only", "--out", str(copy), "--export", str(copy / "docs"))
    assert inside.returncode != 0 and "must be a folder outside the ablation's folder" in inside.stderr
    assert not (copy / "docs").exists()


@pytest.mark.parametrize("table", sorted(ROOT.glob("docs/experiments/ablation/*/table.md")) or [None])
def test_every_row_of_a_committed_table_has_its_headers_columns(table):
    """A departure's name may hold a '|' (p(r | z, u)): escaped, it stays in its cell."""
    if table is None:
        pytest.skip("no ablation table is committed")
    lines = table.read_text().splitlines()
    widths = {}
    for i, line in enumerate(lines):
        if line.startswith("|"):
            head = next(j for j in range(i, -1, -1) if not lines[j - 1].startswith("|"))  # the table's first line
            widths.setdefault(head, len(re.split(r"(?<!\\)\|", lines[head])))
            assert len(re.split(r"(?<!\\)\|", line)) == widths[head], f"{table.name}:{i + 1}: {line}"


def test_a_commit_of_the_ablation_folder_keeps_the_records_and_no_checkpoints_or_episodes(smoke, tmp_path):
    repo = tmp_path / "repo"
    shutil.copytree(smoke, repo, symlinks=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    added = subprocess.run(["git", "-C", str(repo), "add", "--dry-run", "."], capture_output=True, text=True,
                           check=True).stdout  # fmt: skip
    names = {Path(line.split("'")[1]).name for line in added.splitlines()}
    assert names == {".gitignore", "ablation.toml", "ablation.json", "ablate.log", "table.md", "table.csv", "worth.csv",
                     "cell.json", "flights_smoke-pair.csv", "train_log.jsonl", "stages.json"}  # fmt: skip
    # A clone of the commit remakes the same table, the shared collections' and model phases' times included.
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "ablation"], check=True)
    subprocess.run(["git", "clone", "-q", str(repo), str(tmp_path / "clone")], check=True)
    run = ablate(str(SMOKE), "--table-only", "--out", str(tmp_path / "clone"))
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "clone" / "table.md").read_text() == (smoke / "table.md").read_text()


@pytest.mark.slow  # 45 s more: a second run of the command
def test_a_rerun_skips_the_done_cells_and_flies_a_cell_without_its_record_again_to_the_same_flights(smoke):
    cell = smoke / "cells" / "default-agent.gamma" / "seed1"
    before = {p: p.stat().st_mtime_ns for p in smoke.glob("cells/*/seed*/cell.json")}
    flown = flights(cell / "flights_smoke-pair.csv")
    table = (smoke / "table.csv").read_text()
    (cell / "cell.json").unlink()  # as a kill in its flights leaves it
    run = ablate(str(SMOKE), "--cpus", "2", "--out", str(smoke))
    assert run.returncode == 0, run.stderr[-3000:]
    after = {p: p.stat().st_mtime_ns for p in smoke.glob("cells/*/seed*/cell.json")}
    assert [p for p in after if after[p] != before.get(p)] == [cell / "cell.json"]
    assert json.loads((cell / "stages.json").read_text()).keys() == {"train_r0"}  # its training kept, not rerun
    assert flights(cell / "flights_smoke-pair.csv") == flown
    strip = [line.rsplit(",", 3)[0] for line in table.splitlines()]  # the compute columns may differ
    assert [line.rsplit(",", 3)[0] for line in (smoke / "table.csv").read_text().splitlines()] == strip


@pytest.mark.slow  # about a minute each: the smoke ablation started and stopped in its first training
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])  # Ctrl-C, and kill (a background run)
def test_a_ctrl_c_or_kill_stops_the_ablation_within_seconds_and_records_its_compute(tmp_path, stop):
    out = tmp_path / "stopped"
    command = [sys.executable, "-m", "harness.cli", "ablate", str(SMOKE), "--cpus", "2", "--out", str(out)]
    run = subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not list(out.glob("cells/*/seed*/logs/train_r0.log")) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert run.poll() is None, "the smoke ablation ended before its first training started"
    run.send_signal(stop)
    stopped = time.monotonic()
    run.communicate(timeout=60)
    assert time.monotonic() - stopped < 30 and run.returncode != 0
    assert not list(out.glob("cells/*/seed*/cell.json"))  # stopped in its first training: no cell finished
    assert len(json.loads((out / "ablation.json").read_text())["runs"]) == 1 and (out / "table.md").exists()


@pytest.mark.slow  # about a minute: one cell trained again, on one CPU
def test_a_rerun_flies_the_cells_left_trained_before_it_trains_any(smoke, tmp_path):
    copy = tmp_path / "smoke"
    shutil.copytree(smoke, copy, symlinks=True)
    (copy / "cells" / "default-agent.gamma" / "seed1" / "cell.json").unlink()  # trained, not flown
    shutil.rmtree(copy / "cells" / "default" / "seed1")  # not trained, and first in the file
    run = ablate(str(SMOKE), "--cpus", "1", "--out", str(copy))
    assert run.returncode == 0, run.stderr[-3000:]
    flown, trained = (json.loads((copy / "cells" / v / "seed1" / "cell.json").read_text())
                      for v in ("default-agent.gamma", "default"))  # fmt: skip
    assert trained["submitted_at"] >= flown["finished_at"]


def differing(config: str) -> set[str]:
    """The departures table's rows whose keys differ between the paper and the default preset."""
    paper, default = resolved(config, "paper"), resolved(config, "default")
    return {d.name for d in departures() if any(paper[k] != default[k] for k in d.keys)}


@pytest.mark.parametrize("config", ["mocapvel", "lidarvel"])
def test_every_departure_that_differs_is_a_variant_in_each_direction(config):
    ab = Ablation(config=config, seeds=(0,), evaluations={"nine": ("scenarios/fly_to_marker.toml",)})
    found = variants(ab, Path("x.toml"))
    for base in ("paper", "default"):
        assert {v.departure for v in found if v.preset == base and v.departure} == differing(config)
        assert [v.name for v in found if v.preset == base and not v.overlay] == [base]


def test_a_departure_row_added_to_the_table_and_the_preset_makes_two_variants(tmp_path, monkeypatch):
    text = DOC.read_text()
    row = "| Gradient clip 5 | none (§ Objective) | clipped at 5 | a test | `grad_clip` |\n"
    anchor = "| Reward from a readout"
    doc = tmp_path / "learner.md"
    doc.write_text(text.replace(anchor, row + anchor, 1))
    ab = Ablation(config="mocapvel", seeds=(0,), evaluations={"nine": ("scenarios/fly_to_marker.toml",)})
    assert "grad_clip" not in {k for v in variants(ab, Path("x.toml"), doc) for k in v.overlay}
    tables = presets()
    tables["presets"]["default"] = tables["presets"]["default"] | {"grad_clip": 5.0}
    monkeypatch.setattr("learner.training.presets.presets", lambda: tables)
    found = {v.name: v for v in variants(ab, Path("x.toml"), doc)}
    assert found["paper+grad_clip"].overlay == {"grad_clip": 5.0}
    assert found["default-grad_clip"].overlay == {"grad_clip": 1.0}
    assert found["paper+grad_clip"].label == "paper + Gradient clip 5"


def test_a_variant_of_several_departures_sets_each_rows_keys_as_its_single_variant_does():
    """`departures` in a [[variants]] table: the rows removed (or added) together, each with its own values,
    and `set` over them."""
    extra = (ExplicitVariant("default-some", "default", ("agent.knots=2",), None, ("agent.gamma", "iterations")),
             ExplicitVariant("paper-some", "paper", (), None, ("agent.horizon",)),
             ExplicitVariant("default-two", "default", (), None, ("agent.gamma", "iterations")))  # fmt: skip
    ab = Ablation(config="lidarvel", seeds=(0,), evaluations={"nine": ("scenarios/fly_to_marker.toml",)},
                  variants=extra)  # fmt: skip
    found = {v.name: v for v in variants(ab, Path("x.toml"))}
    alone = merge(found["default-agent.gamma"].overlay, found["default-iterations"].overlay)
    assert found["default-some"].overlay == merge(alone, {"agent": {"knots": 2}})
    assert (
        found["default-some"].label == "default − Discount 0.9, − Phased schedule: the model frozen while the "
        "controller trains, agent.knots=2"
    )
    assert found["paper-some"].overlay == found["paper+agent.horizon"].overlay == {"agent": {"horizon": 25}}
    assert found["default-some"].against == "default" and found["paper-some"].against == "paper"
    # Departures alone are read as their direction's variants are: their worth together, signed the same way.
    assert found["default-two"].overlay == alone and found["default-two"].sign == "-"
    assert found["paper-some"].sign == "+" and found["default-some"].sign == ""  # a --set of its own: a change
    assert found["default-two"].carries == ("Discount 0.9", "Phased schedule: the model frozen while the controller "
                                            "trains")  # fmt: skip
    bad = replace(ab, variants=(ExplicitVariant("x", "default", departures=("agent.gama",)),))
    with pytest.raises(ValueError, match=r"^x\.toml: variant 'x': departures \['agent\.gama'\]: no row"):
        variants(bad, Path("x.toml"))


# A good file: these top-level keys and the [evaluations] table; each bad case changes one thing.
GOOD = {"config": '"mocapvel"', "seeds": "[0, 1]", "directions": '["remove"]', "departures": '["agent.gamma"]'}
NINE = '[evaluations]\nnine = ["scenarios/fly_to_marker.toml"]\n'


@pytest.mark.parametrize("keys, tables, message", [
    ({"colour": "'red'"}, NINE, "unknown key(s) ['colour']"),
    ({"paper": "'papper'"}, NINE, "preset 'papper'"),
    ({"protocol": "'round1'"}, NINE, "protocol 'round1'"),
    ({"seeds": "[0, 0]"}, NINE, "name a seed twice"),
    ({"iteration_scale": "2.0"}, NINE, "iteration_scale 2.0"),
    ({"departures": "['agent.gama']"}, NINE, "departures ['agent.gama']"),
    ({"departures": "['vld.reward_head']"}, NINE, "relative_goal needs reward_head"),
    ({}, NINE + "[[variants]]\nname = 'x'\nbase = 'paper'\nset = ['agent.nope=1']\n", "unknown key(s) ['nope']"),
    ({}, NINE + "[[variants]]\nname = 'x'\nbase = 'papr'\n", "base 'papr'"),
    ({}, NINE + "[[needs]]\ndeparture = 'agent.gamma'\nalso = ['x.y']\ndirection = 'add'\nwhy = '.'\n",
     "needs names ['x.y']"),
    ({}, '[evaluations]\nnine = ["scenarios/nowhere.toml"]\n', "nowhere.toml"),
])  # fmt: skip
def test_a_bad_ablation_file_is_one_line_naming_the_file_before_any_work(tmp_path, capsys, keys, tables, message):
    path = tmp_path / "bad.toml"
    path.write_text("".join(f"{k} = {v}\n" for k, v in (GOOD | keys).items()) + tables)
    assert main(["ablate", str(path), "--cpus", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and str(path) in err
    assert not (tmp_path / "out" / "cells").exists()


@pytest.mark.parametrize("name, directions", [("mocapvel", ("paper", "default")), ("lidarvel", ("default",))])
def test_the_committed_ablations_check_and_hold_three_seeds_of_every_variant(name, directions, tmp_path):
    path = ROOT / "ablations" / f"{name}.toml"
    ab = load_ablation(path)
    found, collections, moot = cells(ab, path, tmp_path, 2)
    by_variant = {c.variant.name: [x.seed for x in found if x.variant.name == c.variant.name] for c in found}
    assert all(seeds == [0, 1, 2] for seeds in by_variant.values()) and sorted(collections) == [0, 1, 2]
    made = {v.departure for c in found for v in [c.variant] if v.departure}
    assert made | {v.departure for v in moot} == differing(name)
    assert {c.variant.preset for c in found} == set(directions)
    assert all([s.name for s in c.steps] == ["train_r0"] for c in found)
    if name == "mocapvel":
        assert {"paper-no-model-gradient", "paper-no-critic"} <= set(by_variant)
    # Cells share their seed's model phase where only the agent's settings differ from the default preset's, and
    # not where the policy's shape does (its initial draws precede the model phase's), nor on the paper's schedule.
    agent_only = {c.variant.name for c in found if c.variant.preset == "default" and set(c.variant.overlay) == {"agent"}
                  and "knots" not in c.variant.overlay["agent"]}  # fmt: skip
    assert {c.variant.name for c in found if c.model_phase} == agent_only | {"default"}
    assert all(c.model_phase.out == tmp_path / "data" / f"seed{c.seed}" / "model_phase" for c in found if c.model_phase)


@pytest.mark.slow  # about 8 minutes on the shared machine: a whole pipeline per cell
def test_the_full_protocol_runs_each_cells_pipeline_and_flies_the_round_it_chose(tmp_path):
    text = SMOKE.read_text().replace('protocol = "round0"', 'protocol = "full"').replace("iteration_scale = 0.25", "")
    path = tmp_path / "full.toml"
    path.write_text(text + "rounds = 1\nselect_pairs = 1\npolicy_episode_seconds = 6.0\npolicy_goal_seconds = 3.0\n")
    run = ablate(str(path), "--cpus", "2", "--out", str(tmp_path / "out"))
    assert run.returncode == 0, run.stderr[-3000:]
    for cell in (tmp_path / "out" / "cells").glob("*/seed*"):
        record = json.loads((cell / "cell.json").read_text())
        assert list(record["stages_s"]) == ["collect_pid", "train_r0", "collect_r1", "train_r1", "select"]
        assert record["round"] == json.loads((cell / "selection.json").read_text())["chosen"]
        assert not (cell / "data").is_symlink()
    assert not (tmp_path / "out" / "data").exists()
