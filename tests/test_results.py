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
from hypothesis import given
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
