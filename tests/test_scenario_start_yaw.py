"""A yaw-active pair's start_yaw_deg is the yaw the drone starts at; only an absent one is drawn from the seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import harness.evaluate as ev
from harness.evaluate import Job, job_seed
from harness.scenarios import ScenarioError, load_scenario, random_pairs

TEXT = """
time_limit_s = 8.0
[settings.yaw_on]
yaw = true
goal_yaw_deg = 0.0
[[settings.yaw_on.pairs]]
start = [0.5, -0.5]
start_yaw_deg = {yaw}
marker = [-0.3, 0.3, 0.0]
[[settings.yaw_on.pairs]]
start = [-0.5, 0.5]
marker = [0.3, -0.3, 0.0]
"""


def started_at(path, pair: int, seed: int) -> float:
    """The start yaw run_job hands the flight (the flight itself stubbed out: only its start matters here)."""
    seen = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ev, "fly", lambda controller, config, start, *a, **k: seen.append(start.rpy_rad[2]))
        ev.run_job(Job(str(path), "yaw_on", pair, 0, "mocapvel", "pid", seed, 8.0))
    return seen[0]


@settings(max_examples=15, deadline=None)
@given(yaw=st.floats(-720.0, 720.0).map(lambda v: round(v, 3)), seed=st.integers(0, 2**31))
def test_a_given_start_yaw_is_honoured_whatever_the_seed(tmp_path_factory, yaw, seed):
    path = tmp_path_factory.mktemp("s") / "yaw.toml"
    path.write_text(TEXT.format(yaw=yaw))
    assert started_at(path, 0, seed) == pytest.approx(math.radians(yaw), abs=1e-12)


def test_an_absent_start_yaw_is_drawn_from_the_flights_seed(tmp_path):
    path = tmp_path / "yaw.toml"
    path.write_text(TEXT.format(yaw=135))
    seeds = [job_seed(0, "yaw_on", 1, r) for r in range(4)]
    drawn = [started_at(path, 1, s) for s in seeds]
    assert drawn == [np.random.default_rng(s).uniform(-math.pi, math.pi) for s in seeds]  # as before: repeatable
    assert len(set(drawn)) == 4 and all(-math.pi <= y <= math.pi for y in drawn)


def test_a_non_finite_start_yaw_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(TEXT.format(yaw="nan"))
    with pytest.raises(ScenarioError, match=r"bad\.toml:8: .*start_yaw_deg"):
        load_scenario(path)


def test_random_pairs_leave_yaw_active_start_yaws_to_each_flight(tmp_path):
    like = load_scenario("scenarios/fly_to_marker.toml")
    path = tmp_path / "r.toml"
    path.write_text(random_pairs(like, 5, seed=1))
    sc = load_scenario(path)
    assert all(p.start_yaw_deg is None for p in sc.settings["yaw_on"].pairs)
    assert all(p.start_yaw_deg % 90 == 0 for p in sc.settings["yaw_off"].pairs)
