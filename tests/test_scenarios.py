"""Scenario rules by hand, scenario files' errors, and the runner and report end to end."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.cli import main
from harness.commands.evaluate import comma_list
from harness.evaluate import plan, run_all
from harness.metrics import judge
from harness.scenarios import MARKER_HEIGHTS_M, PAIR_EXTENT_M, Rules, ScenarioError, load_scenario, random_pairs

RULES = Rules()  # 30 cm, 15 deg, 3 s, 1 s, 25 s
GOAL = np.array([0.0, 0.0, 1.0])


def flight(offsets_m: list[float], yaw: float | list[float] = 0.0, dt: float = 0.072):
    """A trajectory along x at the given distances from the goal, one sample per step."""
    t = np.arange(len(offsets_m)) * dt
    pos = np.stack([GOAL + np.array([d, 0.0, 0.0]) for d in offsets_m])
    return t, pos, np.broadcast_to(np.asarray(yaw, dtype=float), t.shape)


def test_just_inside_the_ball_for_3_s_succeeds_and_the_time_is_the_window_start():
    steps_3s = math.ceil(3.0 / 0.072) + 1  # samples spanning at least 3 s
    d = [1.0] * 10 + [0.2999] * steps_3s + [0.05] * 20
    t, pos, yaw = flight(d)
    out = judge(t, pos, yaw, GOAL, 0.0, RULES, with_yaw=False)
    assert out.success and out.time_to_success_s == pytest.approx(10 * 0.072)
    # The final error is the mean over the second after the window: here 0.2999 m at first, then 0.05 m.
    window_end = t[10 + steps_3s - 1]
    after = (t > window_end) & (t <= window_end + 1.0)
    expected = np.mean(np.array(d)[after]) * 100
    assert out.final_position_error_cm == pytest.approx(expected)


def test_just_outside_the_ball_never_succeeds():
    t, pos, yaw = flight([0.3001] * 100)
    out = judge(t, pos, yaw, GOAL, 0.0, RULES, with_yaw=False)
    assert not out.success and math.isnan(out.time_to_success_s) and math.isnan(out.final_position_error_cm)


def test_the_window_must_last_the_full_3_s():
    short = math.ceil(3.0 / 0.072)  # one sample short of spanning 3 s
    t, pos, yaw = flight([0.1] * short + [0.5] + [0.1] * short)
    assert not judge(t, pos, yaw, GOAL, 0.0, RULES, with_yaw=False).success
    t, pos, yaw = flight([0.1] * (short + 1) + [0.1] * 20)
    assert judge(t, pos, yaw, GOAL, 0.0, RULES, with_yaw=False).success


def test_leaving_the_ball_restarts_the_window():
    n = math.ceil(3.0 / 0.072) + 1
    t, pos, yaw = flight([0.1] * 20 + [0.4] + [0.1] * (n + 15))
    out = judge(t, pos, yaw, GOAL, 0.0, RULES, with_yaw=False)
    assert out.time_to_success_s == pytest.approx(21 * 0.072)


def test_yaw_wraps_at_180_degrees():
    n = math.ceil(3.0 / 0.072) + 20
    goal_yaw = math.radians(179.0)
    t, pos, _ = flight([0.0] * n)
    yaw = np.full(n, math.radians(-175.0))  # 6 degrees from 179 across the wrap, not 354
    out = judge(t, pos, yaw, GOAL, goal_yaw, RULES, with_yaw=True)
    assert out.success and out.final_yaw_error_deg == pytest.approx(6.0)
    yaw = np.full(n, math.radians(-164.0))  # 17 degrees: outside 15
    assert not judge(t, pos, yaw, GOAL, goal_yaw, RULES, with_yaw=True).success


def test_without_yaw_the_yaw_error_is_ignored():
    n = math.ceil(3.0 / 0.072) + 20
    t, pos, _ = flight([0.0] * n)
    out = judge(t, pos, np.full(n, 2.0), GOAL, 0.0, RULES, with_yaw=False)
    assert out.success and math.isnan(out.final_yaw_error_deg)


GOOD = """
time_limit_s = 8.0
[settings.yaw_off]
yaw = false
[[settings.yaw_off.pairs]]
start = [0.5, -0.5]
start_yaw_deg = 90
marker = [-0.3, 0.3, 0.0]
"""


@pytest.mark.parametrize(
    "edit, line, field",
    [
        (("start = [0.5, -0.5]", "start = [1.45, -0.5]"), 6, "start"),
        (("marker = [-0.3, 0.3, 0.0]", "marker = [-0.3, 0.3, 1.5]"), 8, "marker"),
        (("start_yaw_deg = 90\n", ""), 5, "start_yaw_deg"),
        (("marker = [-0.3, 0.3, 0.0]", "marker = [-0.3, 0.3, 0.0]\nspeed = 3"), 9, "speed"),
        (("time_limit_s = 8.0", "time_limit = 8.0"), 2, "time_limit"),
        (("start_yaw_deg = 90", "start_yaw_deg = 45"), 7, "cardinal"),
    ],
)
def test_bad_scenario_files_name_the_file_the_line_and_the_field(tmp_path, edit, line, field):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*edit))
    with pytest.raises(ScenarioError, match=rf"bad\.toml:{line}: .*{field}"):
        load_scenario(path)


def test_the_shipped_scenario_has_nine_pairs_per_setting():
    sc = load_scenario("scenarios/fly_to_marker.toml")
    assert {k: len(v.pairs) for k, v in sc.settings.items()} == {"yaw_off": 9, "yaw_on": 9}
    assert [p.start for p in sc.settings["yaw_off"].pairs] == [p.start for p in sc.settings["yaw_on"].pairs]
    assert sc.settings["yaw_on"].yaw and not sc.settings["yaw_off"].yaw


def test_a_controller_that_returns_nan_or_raises_fails_its_flight_and_the_run_goes_on(tmp_path):
    path = tmp_path / "one.toml"
    path.write_text(GOOD)
    sc = load_scenario(path)
    jobs = [j for c in ("controllers:NanController", "controllers:RaisingController", "pid")
            for j in plan(sc, ["yaw_off"], ["mocapvel"], c, 1, 0, None)]  # fmt: skip
    results = run_all(jobs, workers=1)
    nan, raising, pid = results
    assert not nan.success and "NaN" in nan.error
    assert not raising.success and "blew up" in raising.error
    assert pid.success and pid.error == ""


def test_evaluate_end_to_end_writes_the_report_with_every_figure(tmp_path):
    scenario = tmp_path / "one.toml"
    scenario.write_text(GOOD)
    out = tmp_path / "report"
    cmd = [sys.executable, "-m", "harness.cli", "evaluate", "--controller", "pid", "--config", "mocapvel,mocap",
           "--scenarios", str(scenario), "--out", str(out), "--workers", "2"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    report = (out / "report.md").read_text()
    for figure in ("error_over_time.png", "quiver_mocapvel.png", "quiver_mocap.png"):
        assert f"]({figure})" in report and (out / figure).stat().st_size > 10_000
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["config"] for r in rows] == ["mocapvel", "mocap"]
    assert all(r["success"] == "True" for r in rows)
    for r in rows:
        rrd = Path(r["recording"])
        assert rrd.is_file() and rrd.stat().st_size > 10_000
    assert "| PID on the mocap (MocapVel drone) | 100% (1/1) |" in report  # the PID flies on the mocap


def test_comma_separated_options_take_every_named_item_and_refuse_naming_none(tmp_path, capsys):
    assert comma_list(" mocapvel, mocap,,", "--config") == ["mocapvel", "mocap"]
    out = tmp_path / "never"
    for option, value in (("--config", " , "), ("--setting", ",")):
        assert main(["evaluate", "--controller", "pid", option, value, "--out", str(out)]) != 0
        assert f"{option} '{value}': names nothing" in capsys.readouterr().err
    assert not out.exists()  # refused before any flight or report


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 30))
def test_random_pairs_make_a_valid_file_with_the_rules_of_the_one_they_are_like(seed, count):
    like = load_scenario("scenarios/fly_to_marker.toml")
    text = random_pairs(like, count, seed)
    assert random_pairs(like, count, seed) == text  # the seed decides
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "pairs.toml"
        path.write_text(text)
        drawn = load_scenario(path)  # inside the cage, 0.2 m off the walls, cardinal yaws with yaw off
    assert drawn.rules == like.rules and drawn.settings.keys() == like.settings.keys()
    for name, setting in drawn.settings.items():
        assert (setting.yaw, setting.goal_yaw_deg) == (like.settings[name].yaw, like.settings[name].goal_yaw_deg)
        assert len(setting.pairs) == count
        xy = np.array([(*p.start, *p.marker[:2]) for p in setting.pairs])
        assert np.abs(xy).max() <= PAIR_EXTENT_M
        assert {p.marker[2] for p in setting.pairs} <= set(MARKER_HEIGHTS_M)
    assert random_pairs(like, count, seed + 1) != text


def test_flyhil_pairs_writes_a_file_that_evaluate_reads(tmp_path):
    out = tmp_path / "unseen.toml"
    assert main(["pairs", "--count", "3", "--seed", "5", "--out", str(out)]) == 0
    jobs = plan(load_scenario(out), ["yaw_off"], ["mocapvel"], "pid", 1, 0, None)
    assert len(jobs) == 3
    assert main(["pairs", "--count", "0", "--out", str(out)]) == 2  # a clear error, the file kept
    assert len(load_scenario(out).settings["yaw_off"].pairs) == 3
