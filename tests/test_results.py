"""RESULTS.md is generated from results/ (harness/results.py, `flyhil results`), and is current."""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness import results
from harness.commands import results as command

ROOT = results.ROOT
ROWS = sorted(p.parent for p in (ROOT / "results").glob("*/row.json"))


def test_results_md_is_current():
    """The committed RESULTS.md is what `flyhil results` generates from the committed rows."""
    assert ROWS, "no committed rows under results/"
    assert ROOT / "RESULTS.md" not in results.stale(ROOT), "RESULTS.md is stale: run `flyhil results` and commit it"


def test_readme_block_is_current():
    """So is the README's block between the results markers."""
    assert ROOT / "README.md" in results.generate(ROOT), "README.md has lost its results markers"
    assert ROOT / "README.md" not in results.stale(ROOT), "README.md is stale: run `flyhil results` and commit it"


def _parse(cell: str) -> tuple[float, float]:
    mean, sd = cell.split(" ± ")
    return float(mean), float(sd)


@pytest.mark.parametrize("folder", ROWS, ids=[p.name for p in ROWS])
def test_aggregation_matches_an_independent_count(folder):
    """Recomputed straight from the committed results.csv with csv and statistics."""
    with (folder / "results.csv").open(newline="") as fh:
        flights = list(csv.DictReader(fh))
    ok = [f for f in flights if f["success"] == "True"]
    finals = [float(f["final_position_error_cm"]) for f in ok]
    finals = [x for x in finals if not math.isnan(x)]
    row = results.read_row(folder)
    assert (row.stats.successes, row.stats.flights) == (len(ok), len(flights))
    assert row.stats.success == f"{round(100 * len(ok) / len(flights))}% ({len(ok)}/{len(flights)})"
    assert row.stats.wall_hits == sum(f["hit_wall"] == "True" for f in flights)
    if finals:
        mean, sd = _parse(row.stats.position_cm)
        assert abs(mean - statistics.mean(finals)) <= 0.005 + 1e-9
        assert abs(sd - statistics.pstdev(finals)) <= 0.005 + 1e-9
    else:
        assert row.stats.position_cm == "–"
    meta = json.loads((folder / "row.json").read_text())
    if meta["controller"] != "pid":  # the row names the model it flew and how
        assert len(meta["model_sha256"]) == 64 and len(meta["model_commit"]) == 40
        assert {"code_version", "command"} <= set(meta["trained_from"])
        assert meta["preset"] and meta["trim"] in ("auto", "off") and meta["position"] in ("measured", "readout")


def test_a_known_row_by_hand():
    """MocapVel yaw disabled with the goal trim, as flyhil evaluate's report printed it."""
    folder = ROOT / "results" / "mocapvel-yaw-off-trim-auto"
    if not folder.is_dir():
        pytest.skip("row not committed")
    s = results.read_row(folder).stats
    assert (s.success, s.time_s, s.position_cm, s.yaw_deg, s.wall_hits) == (
        "100% (9/9)", "1.54 ± 0.21", "0.99 ± 0.35", "–", 0)  # fmt: skip


finite = st.floats(min_value=0.0, max_value=500.0, allow_nan=False)
flight = st.builds(results.Flight, success=st.booleans(), time_to_success_s=finite,
                   final_position_error_cm=st.one_of(finite, st.just(math.nan)),
                   final_yaw_error_deg=st.one_of(finite, st.just(math.nan)), hit_wall=st.booleans(),
                   disarmed=st.booleans(), error=st.sampled_from(["", "boom"]))  # fmt: skip


@given(st.lists(flight, min_size=1, max_size=30), st.booleans())
def test_aggregate_property(flights, with_yaw):
    s = results.aggregate(flights, with_yaw)
    ok = [f for f in flights if f.success]
    assert (s.flights, s.successes) == (len(flights), len(ok))
    assert s.success == f"{100 * len(ok) / len(flights):.0f}% ({len(ok)}/{len(flights)})"
    assert s.wall_hits == sum(f.hit_wall for f in flights)
    assert s.errors == sum(f.error != "" for f in flights)
    for cell, values in ((s.time_s, [f.time_to_success_s for f in ok]),
                         (s.position_cm, [f.final_position_error_cm for f in ok]),
                         (s.yaw_deg if with_yaw else None, [f.final_yaw_error_deg for f in ok])):  # fmt: skip
        if cell is None:
            assert s.yaw_deg == "–"
            continue
        v = [x for x in values if not math.isnan(x)]  # NaN finals are left out, as the report leaves them out
        if not v:
            assert cell == "–"
            continue
        mean, sd = _parse(cell)
        assert abs(mean - statistics.mean(v)) <= 0.005 + 1e-9
        assert abs(sd - statistics.pstdev(v)) <= 0.005 + 1e-9


def _tmp_root(tmp_path: Path) -> Path:
    """A checkout with one committed row (or a made-up one where none is committed)."""
    (tmp_path / "results").mkdir()
    if ROWS:
        shutil.copytree(ROWS[0], tmp_path / "results" / ROWS[0].name)
        return tmp_path
    row = tmp_path / "results" / "pid-mocapvel-yaw-off"
    row.mkdir()
    meta = dict.fromkeys(results.REQUIRED)
    meta.update(configuration="mocapvel", setting="yaw_off", controller="pid", preset="n/a", trim="n/a",
                position="n/a", scenarios={"path": "s.toml", "sha256": "0" * 64}, seed=0, command="flyhil evaluate",
                wall_s=1.0)  # fmt: skip
    (row / "row.json").write_text(json.dumps(meta))
    flights = "yaw_off,mocapvel,True,1.0,2.0,nan,False,False,\n"
    (row / "results.csv").write_text(",".join(results.CSV_COLUMNS) + "\n" + flights)
    return tmp_path


def test_missing_field_is_a_one_line_error_naming_the_file(tmp_path):
    root = _tmp_root(tmp_path)
    row_json = next((root / "results").glob("*/row.json"))
    meta = json.loads(row_json.read_text())
    del meta["model_commit"]
    row_json.write_text(json.dumps(meta))
    with pytest.raises(ValueError) as e:
        results.generate(root)
    assert str(row_json) in str(e.value) and "model_commit" in str(e.value) and "\n" not in str(e.value)


def test_missing_results_csv_is_a_one_line_error_naming_the_file(tmp_path):
    root = _tmp_root(tmp_path)
    csv_path = next((root / "results").glob("*/results.csv"))
    csv_path.unlink()
    with pytest.raises(ValueError) as e:
        results.generate(root)
    assert str(csv_path) in str(e.value) and "\n" not in str(e.value)


def test_missing_row_json_is_an_error(tmp_path):
    root = _tmp_root(tmp_path)
    row_json = next((root / "results").glob("*/row.json"))
    row_json.unlink()
    with pytest.raises(ValueError, match=r"row\.json: missing"):
        results.generate(root)


def test_check_then_write_then_check(tmp_path, capsys):
    root = _tmp_root(tmp_path)
    readme = root / "README.md"
    readme.write_text(f"# x\n\nbefore\n{results.BEGIN}\nold\n{results.END}\nafter\n")
    args = argparse.Namespace(check=True, root=root)
    assert command.run(args) == 1
    err = capsys.readouterr().err.strip()
    assert "RESULTS.md" in err and "README.md" in err and "\n" not in err
    assert not (root / "RESULTS.md").exists() and "old" in readme.read_text()  # --check writes nothing
    assert command.run(argparse.Namespace(check=False, root=root)) == 0
    text = readme.read_text()
    assert text.startswith("# x\n\nbefore\n") and text.endswith(f"{results.END}\nafter\n") and "\nold\n" not in text
    assert "flyhil results" in (root / "RESULTS.md").read_text().splitlines()[2]
    assert command.run(args) == 0
    assert not list(root.glob(".*.tmp"))  # the atomic writes left no temp files


def test_readme_without_markers_is_left_alone(tmp_path):
    root = _tmp_root(tmp_path)
    (root / "README.md").write_text("# x\nno markers\n")
    assert set(results.generate(root)) == {root / "RESULTS.md"}
    results.write(root)
    assert (root / "README.md").read_text() == "# x\nno markers\n"


def test_nothing_heavy_is_imported():
    """`flyhil --help` stays fast: the command module and the generator import no numpy, torch or learner."""
    code = ("import sys, harness.commands.results, harness.results; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('numpy', 'torch', 'matplotlib', 'learner')]; "
            "assert not bad, bad")  # fmt: skip
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


# `flyhil results add`: a row made by committed code from a folder that `flyhil evaluate` wrote.

MODEL = "models/mocapvel-yaw-off.pt"
# The fields a re-made row must agree on with the committed one; model_commit and evaluated_at are the checkout's,
# wall_s the report's.
AGREE = ("configuration", "setting", "controller", "model_sha256", "trained_from", "preset", "preset_overrides",
         "trim", "trim_source", "relative_position", "position", "seed", "command", "workers")  # fmt: skip


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout.strip()


def _committed_checkout(tmp_path: Path) -> Path:
    """A clean git checkout holding the model and the scenario file, committed: the code that 'flew'."""
    code = tmp_path / "code"
    for rel in (MODEL, "scenarios/fly_to_marker.toml"):
        (code / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, code / rel)
    _git(tmp_path, "init", "-q", str(code))
    _git(code, "add", ".")
    _git(code, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "model")
    return code


def _committed_row(row_id: str) -> dict:
    path = ROOT / "results" / row_id / "row.json"
    if not path.is_file():
        pytest.skip(f"{row_id} not committed")
    return json.loads(path.read_text())


def _fake_evaluation(folder: Path, row_id: str) -> Path:
    """report.md's command line (and wall time) and results.csv as flyhil evaluate wrote them for a committed row."""
    folder.mkdir(parents=True)
    old = _committed_row(row_id)
    command, wall = old["command"], old["flights_wall_s"]
    (folder / "report.md").write_text(f"# Fly to marker\n\nCommand: `{command}` ({wall} s wall time). Goal trim.\n")
    shutil.copyfile(ROOT / "results" / row_id / "results.csv", folder / "results.csv")
    return folder


def test_add_remakes_a_committed_row(tmp_path):
    """From the report and results.csv of a committed row, `add` makes its row.json again: the same model,
    provenance, preset, trim source and position source (resolved by the real checkpoint), the same figures."""
    row_id = "mocapvel-yaw-off-trim-auto"
    old = _committed_row(row_id)
    code = dest = _committed_checkout(tmp_path)  # the rows are written into the checkout that flew them
    evaluation = _fake_evaluation(tmp_path / "eval", row_id)
    [folder] = results.add_rows([(evaluation, row_id)], dest=dest, code=code, eval_machine="2 shared CPU cores")
    new = json.loads((folder / "row.json").read_text())
    assert list(new) == list(old)  # the fields the committed rows have, in their order
    assert {k: new.get(k) for k in AGREE} == {k: old.get(k) for k in AGREE}
    assert (new["trim"], new["trim_source"], new["position"]) == ("auto", "mocap", "measured")
    assert new["scenarios"] == old["scenarios"]
    assert new["model_commit"] == new["evaluated_at"] == _git(code, "rev-parse", "HEAD")
    assert (new["wall_s"], new["flights_wall_s"]) == (float(old["flights_wall_s"]), old["flights_wall_s"])
    assert new["eval_machine"] == "2 shared CPU cores"
    assert results.read_row(folder).stats == results.read_row(ROOT / "results" / row_id).stats
    assert not list(folder.glob(".*.tmp"))


def test_add_a_real_evaluation_on_drawn_pairs(tmp_path):
    """A real (short) flight of the committed model's policy alone on the drawn pairs of seed 1, from a file
    outside the checkout: the file is copied into results/scenarios/ with made_by, and the flight is the committed
    row's first, to the bit."""
    row_id = "mocapvel-yaw-off-policy-alone-pairs1"
    old = _committed_row(row_id)
    flyhil = Path(sys.executable).parent / "flyhil"
    if not flyhil.is_file():
        pytest.skip("no flyhil script beside this Python")
    code, dest, out = _committed_checkout(tmp_path), tmp_path / "dest", tmp_path / "eval"
    pairs = tmp_path / "pairs1.toml"
    shutil.copyfile(ROOT / old["scenarios"]["path"], pairs)
    subprocess.run([str(flyhil), "evaluate", "--controller", MODEL, "--config", "mocapvel", "--setting", "yaw_off",
                    "--scenarios", str(pairs), "--policy-alone", "--pairs", "1", "--workers", "1", "--time-limit", "8",
                    "--out", str(out)], check=True, cwd=ROOT, capture_output=True)  # fmt: skip
    (dest / "results").mkdir(parents=True)
    made_by = "flyhil pairs --count 12 --seed 1"
    [folder] = results.add_rows([(out, "x")], dest=dest, code=code, made_by=made_by)
    new = json.loads((folder / "row.json").read_text())
    same = ("configuration", "setting", "controller", "model_sha256", "trained_from", "preset", "preset_overrides",
            "trim_source", "seed")  # fmt: skip
    assert {k: new.get(k) for k in same} == {k: old.get(k) for k in same}
    # --policy-alone is --trim off --relative-position readout
    assert (new["trim"], new["relative_position"], new["position"]) == ("off", "readout", "readout")
    assert new["scenarios"] == {"path": "results/scenarios/pairs1.toml", "sha256": old["scenarios"]["sha256"],
                                "made_by": made_by}  # fmt: skip
    assert results.sha256(dest / "results/scenarios/pairs1.toml") == old["scenarios"]["sha256"]
    assert new["workers"] == 1 and "eval_machine" not in new
    with (folder / "results.csv").open(newline="") as fh, (ROOT / "results" / row_id / "results.csv").open() as gh:
        flown, committed = next(csv.DictReader(fh)), next(csv.DictReader(gh))
    del flown["recording"], committed["recording"]
    assert flown == committed


def _cli(args: list[str], capsys) -> tuple[int, str]:
    from harness.cli import main

    code = main(args)
    return code, capsys.readouterr().err.strip()


def test_add_refuses_a_folder_without_a_report(tmp_path, capsys):
    (tmp_path / "eval").mkdir()
    code, err = _cli(["results", "add", str(tmp_path / "eval"), "--root", str(tmp_path)], capsys)
    assert code == 2 and "report.md: missing" in err and "\n" not in err


def test_add_refuses_an_existing_row_without_replace(tmp_path, capsys):
    evaluation = _fake_evaluation(tmp_path / "eval", "pid-mocapvel-yaw-off")
    (tmp_path / "results" / "eval").mkdir(parents=True)
    code, err = _cli(["results", "add", str(evaluation), "--root", str(tmp_path)], capsys)
    assert code == 2 and "exists: --replace" in err and "\n" not in err


def test_add_refuses_a_dirty_checkout(tmp_path):
    code, dest = _committed_checkout(tmp_path), tmp_path / "dest"
    evaluation = _fake_evaluation(tmp_path / "eval", "pid-mocapvel-yaw-off")
    (code / "scenarios/fly_to_marker.toml").write_text("changed\n")
    with pytest.raises(ValueError, match="dirty") as e:
        results.add_rows([(evaluation, "pid")], dest=dest, code=code)
    assert "\n" not in str(e.value) and not dest.exists()


def test_add_a_pid_row_and_replace_it(tmp_path):
    """The PID's model fields are null; a second add of the same id needs replace=True (the first row, in the
    checkout's results/, does not make it dirty)."""
    code = dest = _committed_checkout(tmp_path)
    evaluation = _fake_evaluation(tmp_path / "eval", "pid-mocapvel-yaw-off")
    old = _committed_row("pid-mocapvel-yaw-off")
    [folder] = results.add_rows([(evaluation, "pid-mocapvel-yaw-off")], dest=dest, code=code,
                                eval_machine=old["eval_machine"])  # fmt: skip
    new = json.loads(folder.joinpath("row.json").read_text())
    del new["evaluated_at"], old["evaluated_at"]
    assert new == old
    with pytest.raises(ValueError, match="--replace"):
        results.add_rows([(evaluation, "pid-mocapvel-yaw-off")], dest=dest, code=code)
    assert results.add_rows([(evaluation, "pid-mocapvel-yaw-off")], dest=dest, code=code, replace=True) == [folder]


def test_add_command_line(capsys):
    from harness.cli import parser

    args = parser().parse_args(["results", "add", "a", "b", "--made-by", "flyhil pairs --seed 1", "--replace"])
    assert (args.action, args.evaldirs, args.made_by, args.replace) == ("add", [Path("a"), Path("b")],
                                                                        "flyhil pairs --seed 1", True)  # fmt: skip
    assert parser().parse_args(["results", "--check"]).action is None
    code, err = _cli(["results", "add", "a", "b", "--id", "x"], capsys)
    assert code == 2 and "one EVALDIR" in err


@pytest.mark.parametrize(("command", "expected"), [
    ("flyhil reproduce --config mocap --yaw on --out /r", ("default", None)),
    ("flyhil reproduce --config mocap --yaw off --agent-iterations 3000 --round-fraction 0.33 --out /r",
     ("default", "--agent-iterations 3000 --round-fraction 0.33")),
    ("flyhil reproduce --preset fast --config lidar --out=/r --rounds 1", ("fast", "--rounds 1")),
    ("flyhil reproduce --preset=default,x.toml --yaw off", ("default,x.toml", None)),
    ("flyhil reproduce --preset paper --scenarios scenarios/fly_to_marker.toml --out /r", ("paper", None)),
    ("flyhil reproduce --scenarios=my.toml --out /r", ("default", "--scenarios=my.toml")),
])  # fmt: skip
def test_preset_of(command, expected):
    assert results.preset_of(command) == expected


def test_a_model_a_sweep_trained_names_the_preset_of_its_row_in_the_sweep_file_as_it_was_then(tmp_path):
    """`flyhil sweep` records `flyhil sweep FILE (row R, seed N)`: the row's preset and options come from the sweep
    file at the model's commit, not from what the file says now."""
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    (tmp_path / "s.toml").write_text('preset = "default"\nset = ["agent.horizon=10"]\nseeds = [0, 2]\n'
                                     'evaluations = ["e.toml"]\n[pipeline]\nrounds = 1\nsample_policy = true\n'
                                     '[[rows]]\nconfig = "mocap"\nyaw = "on"\npreset = "paper"\n'
                                     '[[rows]]\nconfig = "mocapvel"\n')  # fmt: skip
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    subprocess.run([*git, "add", "s.toml"], check=True)
    subprocess.run([*git, "commit", "-qm", "s"], check=True)
    commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    (tmp_path / "s.toml").write_text('preset = "tiny"\n')
    of = lambda command: results.preset_of(command, tmp_path, commit)  # noqa: E731
    assert of("flyhil sweep s.toml (row mocap-yaw-on, seed 2)") == (
        "paper",
        "--set agent.horizon=10 --rounds 1 --sample-policy --seed 2",
    )
    assert of("flyhil sweep s.toml (row mocapvel-yaw-off, seed 0)") == (
        "default",
        "--set agent.horizon=10 --rounds 1 --sample-policy",
    )
    with pytest.raises(ValueError, match="no row 'lidar-yaw-off'"):
        of("flyhil sweep s.toml (row lidar-yaw-off, seed 0)")


# Real-time rows: `flyhil evaluate --realtime` folders, kept with their timing.json, shown beside their lockstep twin.

LOCKSTEP_PID = "pid-mocapvel-yaw-off"


def _flight_timing(n: int, setting: str = "yaw_off", config: str = "mocapvel") -> dict:
    """One flight's entry in timing.json, in the onboard program's format, its figures a function of n."""
    fig = lambda k: {"n": 100, "p50": float(k), "p99": float(2 * k), "max": float(3 * k)}  # noqa: E731
    return {"setting": setting, "config": config, "pair": n, "repeat": 0, "world_lag_s": 0.001 * n, "i2c": {},
            "tof_faults": 0, "timing": {"period_jitter": fig(n), "tick_late": fig(n + 1), "step_work": fig(n + 2),
                                        "tof_poll": {"n": 0}, "msp_rtt": fig(0.5 * n), "msp_reply": fig(9),
                                        "age_mocap_pose": fig(n + 3), "age_goal": fig(1000), "overruns": n,
                                        "missed_ticks": 1, "msp_unanswered": 0.0}}  # fmt: skip


def _realtime_evaluation(folder: Path, lockstep_id: str = LOCKSTEP_PID) -> Path:
    """A committed lockstep row's flights as if flown by its command with --realtime (and no --workers)."""
    _fake_evaluation(folder, lockstep_id)
    command = _committed_row(lockstep_id)["command"].replace(" --workers 2", "")
    command = command.replace("evaluate", "evaluate --realtime")
    (folder / "report.md").write_text(f"# Fly to marker\n\nCommand: `{command}` (120 s wall time).\n")
    flights = len((folder / "results.csv").read_text().splitlines()) - 1
    (folder / "timing.json").write_text(json.dumps([_flight_timing(n) for n in range(flights)]))
    return folder


def test_add_a_realtime_row_shown_beside_its_lockstep_twin(tmp_path):
    """--realtime in the report's command makes a row of mode realtime with the folder's timing.json; RESULTS.md
    puts it right below its lockstep twin, computes the wall-clock table from it, and the README block and the
    lockstep tables leave it out."""
    code = dest = _committed_checkout(tmp_path)
    shutil.copytree(ROOT / "results" / LOCKSTEP_PID, dest / "results" / LOCKSTEP_PID)
    before = results.generate(dest)
    evaluation = _realtime_evaluation(tmp_path / "eval")
    [folder] = results.add_rows([(evaluation, "realtime-pid")], dest=dest, code=code, eval_machine="load 1.5")
    meta = json.loads((folder / "row.json").read_text())
    assert (meta["mode"], meta["workers"], meta["controller"]) == ("realtime", 1, "pid")
    assert (folder / "timing.json").read_bytes() == (evaluation / "timing.json").read_bytes()
    row = results.read_row(folder)
    assert len(row.timing) == row.stats.flights == 9
    [(twin, rt)] = results.twins(results.load_rows(dest))
    assert (twin.id, rt.id) == (LOCKSTEP_PID, "realtime-pid")

    text = results.generate(dest)[dest / "RESULTS.md"]
    lockstep_part, realtime_part = text.split("## Lockstep beside real time")
    assert "| real time |" not in lockstep_part and lockstep_part.count("| PID (full mocap state) |") == 1
    table = [line for line in realtime_part.splitlines() if "| PID (full mocap state) |" in line]
    assert [line.split(" | ")[1] for line in table] == [f"lockstep (`{LOCKSTEP_PID}`)", "real time (`realtime-pid`)"]
    assert table[0].split(" | ")[3:] == table[1].split(" | ")[3:]  # the same flights: the same figures
    # pairs 0..8: period jitter p50s 0..8 (median 4), p99s 0..16 (median 8), the worst max 24
    wall = next(line for line in realtime_part.splitlines() if line.startswith("| `realtime-pid` |"))
    cells = wall.split(" | ")
    assert cells[1] == "4.0 / 8.0 / 24.0" and cells[4] == "–"  # no ToF read in MocapVel
    assert cells[7] == f"{sum(range(9))}/900 (4 %)" and cells[8] == "9/900 (1 %)" and cells[10] == "8 |"
    ages = [line for line in realtime_part.splitlines() if line.startswith("| row | `")]
    assert ages == ["| row | `mocap_pose` |"]  # the goal's age is not a stream's
    assert "load 1.5" in realtime_part and results.REALTIME_NOTE in realtime_part
    readme_free = {p: t for p, t in results.generate(dest).items() if p.name != "RESULTS.md"}
    assert readme_free == {p: t for p, t in before.items() if p.name != "RESULTS.md"}


def test_a_twin_flown_twice_in_real_time_is_shown_once(tmp_path):
    """Two real-time rows of one lockstep row (flown again under another load): the lockstep row once, then both."""
    code = dest = _committed_checkout(tmp_path)
    shutil.copytree(ROOT / "results" / LOCKSTEP_PID, dest / "results" / LOCKSTEP_PID)
    for row_id in ("realtime-a", "realtime-b"):
        results.add_rows([(_realtime_evaluation(tmp_path / row_id), row_id)], dest=dest, code=code)
    text = results.generate(dest)[dest / "RESULTS.md"].split("## Lockstep beside real time")[1]
    modes = [line.split(" | ")[1] for line in text.splitlines() if "| PID (full mocap state) |" in line]
    assert modes == [f"lockstep (`{LOCKSTEP_PID}`)", "real time (`realtime-a`)", "real time (`realtime-b`)"]


def test_a_realtime_row_of_another_model_has_no_twin(tmp_path):
    """A lockstep row of a retrained model is not the real-time row's twin: the real-time row stands alone, said."""
    root = tmp_path
    shutil.copytree(ROOT / "results" / LOCKSTEP_PID, root / "results" / LOCKSTEP_PID)
    rt = root / "results" / "realtime-pid"
    shutil.copytree(ROOT / "results" / LOCKSTEP_PID, rt)
    meta = json.loads((rt / "row.json").read_text())
    (rt / "row.json").write_text(json.dumps({**meta, "mode": "realtime", "seed": 1}))
    (rt / "timing.json").write_text(json.dumps([_flight_timing(n) for n in range(9)]))
    assert [(t, r.id) for t, r in results.twins(results.load_rows(root))] == [(None, "realtime-pid")]
    assert "- `realtime-pid`: no lockstep row" in results.generate(root)[root / "RESULTS.md"]


@pytest.mark.parametrize(("problem", "message"), [
    ("no timing.json", "timing.json: missing"),
    ("too few flights", "not a list of the row's 9 flights"),
    ("another configuration", "flight 0 is of yaw_off/lidar"),
    ("lockstep command", "wall-clock figures, but"),
])  # fmt: skip
def test_add_refuses_a_realtime_folder_that_does_not_add_up(tmp_path, problem, message):
    code, dest = _committed_checkout(tmp_path), tmp_path / "dest"
    evaluation = _realtime_evaluation(tmp_path / "eval")
    if problem == "no timing.json":
        (evaluation / "timing.json").unlink()
    elif problem == "too few flights":
        (evaluation / "timing.json").write_text(json.dumps([_flight_timing(0)]))
    elif problem == "another configuration":
        (evaluation / "timing.json").write_text(json.dumps([_flight_timing(n, config="lidar") for n in range(9)]))
    else:
        report = evaluation / "report.md"
        report.write_text(report.read_text().replace(" --realtime", ""))
    with pytest.raises(ValueError, match=message) as e:
        results.add_rows([(evaluation, "rt")], dest=dest, code=code)
    assert "\n" not in str(e.value) and not dest.exists()


def test_a_realtime_row_replaced_by_a_lockstep_one_loses_its_timing(tmp_path):
    """--replace re-makes a row whole: a lockstep row written over a real-time one keeps no timing.json (which
    would make it unreadable: a lockstep row has none)."""
    code = dest = _committed_checkout(tmp_path)
    [folder] = results.add_rows([(_realtime_evaluation(tmp_path / "rt"), "row")], dest=dest, code=code)
    assert results.read_row(folder).mode == "realtime"
    results.add_rows([(_fake_evaluation(tmp_path / "ls", LOCKSTEP_PID), "row")], dest=dest, code=code, replace=True)
    assert not (folder / "timing.json").exists() and results.read_row(folder).mode == "lockstep"
    (folder / "timing.json").write_text("[]")
    with pytest.raises(ValueError, match="a lockstep row has no wall-clock figures"):
        results.read_row(folder)


summary = st.builds(lambda a, b, c, n: {"n": n, "p50": a, "p99": a + b, "max": a + b + c},
                    finite, finite, finite, st.integers(0, 5))  # fmt: skip


@given(st.lists(summary, min_size=1, max_size=12))
def test_percentiles_property(stats):
    """The median of the flights' p50s and of their p99s, the largest max, over the flights with samples."""
    cell = results.percentiles(tuple({"x": s} for s in stats), "x")
    kept = [s for s in stats if s["n"]]
    if not kept:
        assert cell == "–"
        return
    p50, p99, worst = (float(v) for v in cell.split(" / "))
    want = (statistics.median(s["p50"] for s in kept), statistics.median(s["p99"] for s in kept),
            max(s["max"] for s in kept))  # fmt: skip
    for got, w in zip((p50, p99, worst), want, strict=True):
        assert abs(got - w) <= 0.05 + 1e-9
    assert p50 <= p99 + 0.1 and p99 <= worst + 0.1


@pytest.mark.slow
def test_add_a_real_realtime_evaluation(tmp_path):
    """A real one-pair `flyhil evaluate --realtime` of the PID: the row is of mode realtime, keeps the evaluation's
    timing.json, and its wall-clock table has a loop period jitter and an MSP round trip."""
    flyhil = Path(sys.executable).parent / "flyhil"
    if not flyhil.is_file():
        pytest.skip("no flyhil script beside this Python")
    code, out = _committed_checkout(tmp_path), tmp_path / "eval"
    subprocess.run([str(flyhil), "evaluate", "--realtime", "--controller", "pid", "--config", "mocapvel",
                    "--setting", "yaw_off", "--pairs", "1", "--out", str(out)], check=True, cwd=ROOT,
                   capture_output=True)  # fmt: skip
    [folder] = results.add_rows([(out, "rt")], dest=code, code=code)
    row = results.read_row(folder)
    assert (row.mode, row.meta["workers"], row.stats.flights, len(row.timing)) == ("realtime", 1, 1, 1)
    wall = results.render_wall_clock([row])
    jitter, rtt = wall[2].split(" | ")[1], wall[2].split(" | ")[5]
    assert jitter != "–" and rtt != "–" and float(rtt.split(" / ")[0]) > 0


# The committed ablations (`flyhil ablate`, docs/experiments/ablation/*/worth.csv): RESULTS.md's section and the
# departures table's measured column in docs/learner.md.


def test_the_departures_tables_measured_column_is_current():
    doc = ROOT / results.LEARNER_DOC
    assert doc in results.generate(ROOT), "docs/learner.md's departures table has lost its measured column"
    assert doc not in results.stale(ROOT), "docs/learner.md is stale: run `flyhil results` and commit it"


DOC = """# x

## Departures from the paper

| departure | why | measured benefit | keys |
|---|---|---|---|
| A reward p(r \\| z) | because | old | `vld.a` |
| Not varied | because | old | `vld.b` |
| Acts later | because | old | `warm` |
| A flight option | because | old | |

A second table in the section:

| departure | measured benefit | keys |
|---|---|---|
| A reward p(r \\| z) | kept too | `vld.a` |

## Another table

| departure | measured benefit | keys |
|---|---|---|
| A reward p(r \\| z) | kept | `vld.a` |
"""


def _ablation(root: Path, name: str, rows: list[dict]) -> None:
    folder = root / results.ABLATIONS / name
    folder.mkdir(parents=True)
    (folder / "ablation.toml").write_text(f'config = "{name}"\nseeds = [0, 1, 2]\nprotocol = "round0"\n')
    (folder / "table.csv").write_text("variant,seeds\ndefault,3/3\nx,2/3\n")
    with (folder / "worth.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


finite = st.floats(-100, 100, allow_nan=False)


def _signed(x: float, decimals: int) -> str:
    """An independent rounding: round() then a sign, with no '-0'."""
    r = round(x, decimals) + 0.0
    return f"{'+' if r >= 0 else '-'}{abs(r):.{decimals}f}"


@settings(deadline=None)
@given(benefit=finite, spread=st.floats(0, 50), error=finite | st.just(math.nan), seeds=st.integers(1, 3),
       word=st.sampled_from(["helps", "hurts", "within the spread"]))  # fmt: skip
def test_the_measured_column_quotes_each_ablations_worth_and_nothing_else_changes(benefit, spread, error, seeds, word):
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "docs").mkdir()
        (root / results.LEARNER_DOC).write_text(DOC)
        base = {"name": "v", "variant": "default − A reward p(r | z)", "departure": "A reward p(r | z)", "with": "",
                "direction": "-", "against": "default", "seeds": seeds, "success_benefit": benefit,
                "success_spread": spread, "success_reading": word, "error_benefit": error, "error_spread": 1.5,
                "error_reading": "within the spread"}  # fmt: skip
        moot = base | {"name": "w", "departure": "Acts later", "seeds": 0, "success_reading": results.MOOT,
                       "error_reading": results.MOOT}  # fmt: skip
        _ablation(root, "lidarvel", [base, moot])
        group = base | {"name": "g", "departure": "", "with": "Not varied; A reward p(r | z)"}  # [[variants]]
        _ablation(root, "mocapvel", [base | {"direction": "+", "against": "paper", "seeds": 3, "with": "B; C"}, group])
        text = results.generate(root)[root / results.LEARNER_DOC]
        lines = text.splitlines()
        row = next(line for line in lines if line.startswith("| A reward"))
        cell = row.split(" | ")[2]
        s = "s" if seeds != 1 else ""
        position = f"{_signed(error, 2)} ± 1.50 cm (within the spread)" if math.isfinite(error) else "–"
        worth = f"success {_signed(benefit, 0)} ± {spread:.0f} points ({word}), position {position}"
        together = f"MocapVel (yaw disabled, round0) removed at once with 1 other departures (`g`), {seeds} seed{s}"
        assert cell == (f"LiDARVel (yaw disabled, round0) removed, {seeds} seed{s}: {worth}; "
                        f"MocapVel (yaw disabled, round0) added together with B; C, 3 seeds: {worth}; "
                        f"{together}: {worth}")  # fmt: skip
        assert f"| Not varied | because | {together}: {worth} | `vld.b` |" in lines
        assert f"| Acts later | because | LiDARVel (yaw disabled, round0) removed: {results.MOOT} | `warm` |" in lines
        assert f"| A flight option | because | {results.FLIGHT_TIME} | |" in lines
        assert "| A reward p(r \\| z) | kept | `vld.a` |" in lines  # another section's table: left alone
        assert "| A reward p(r \\| z) | kept too | `vld.a` |" in lines  # and the section's second table
        changed = [(a, b) for a, b in zip(DOC.splitlines(), lines, strict=True) if a != b]
        assert len(changed) == 4 and all("| old |" in a for a, _ in changed)
        md = results.generate(root)[root / results.RESULTS_MD]
        assert "protocol `round0`, training seeds 0, 1, 2; 5 of 6 cells done." in md
        success = f"{_signed(benefit, 0)} ± {spread:.0f} points ({word})"
        assert f"| default − A reward p(r \\| z) | default | {seeds} | {success} |" in md


def test_a_worth_csv_departure_that_no_row_names_is_a_one_line_error(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / results.LEARNER_DOC).write_text(DOC)
    old = {
        "name": "v",
        "variant": "default − Old name",
        "departure": "Old name",
        "direction": "-",
        "against": "default",
        "seeds": 0,
        "success_reading": results.PENDING,
        "error_reading": results.PENDING,
    }
    _ablation(tmp_path, "lidarvel", [old])
    with pytest.raises(ValueError, match=r"lidarvel/worth\.csv: departures \['Old name'\] are no row") as e:
        results.generate(tmp_path)
    assert "\n" not in str(e.value)
    (tmp_path / results.ABLATIONS / "lidarvel" / "table.csv").unlink()
    with pytest.raises(ValueError, match=r"lidarvel: not a committed ablation .*table\.csv"):
        results.generate(tmp_path)
