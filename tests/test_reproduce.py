"""A CI-sized smoke run of the whole pipeline: the stages hand over real data (not: the drone flies well)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from harness import cli, pipeline
from harness.collection import GOAL_XY_M, GoalSchedule, collect
from harness.pipeline import best_round, publish
from learner.onboard.episode import load_folder, save_episode
from learner.onboard.loop import HOVER_HEIGHT_M
from learner.timing import STEP_S
from learner.training.synthetic import flight
from learner.training.train import TrainingDiverged, load_config, train

ONE_PAIR = """
time_limit_s = 6.0
[settings.yaw_off]
yaw = false
[[settings.yaw_off.pairs]]
start = [0.3, -0.3]
start_yaw_deg = 0
marker = [0.0, 0.0, 0.0]
"""


def test_reproduce_smoke_run_hands_real_data_from_stage_to_stage_and_resumes(tmp_path):
    scenario = tmp_path / "one.toml"
    scenario.write_text(ONE_PAIR)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "harness.cli", "reproduce", "--out", str(out), "--pid-minutes", "0.4",
           "--total-minutes", "0.8", "--rounds", "1", "--iterations", "30", "--preset", "tiny",
           "--episode-seconds", "12", "--policy-episode-seconds", "8", "--policy-goal-seconds", "3",
           "--scenarios", str(scenario),
           "--select-pairs", "1", "--workers", "1"]  # fmt: skip
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    episodes = load_folder(out / "data")
    names = {e.name.split("-")[0] for e in episodes}
    assert names == {"pid", "policy1"}  # the learnt controller flew the second round
    policy = [e for e in episodes if e.name.startswith("policy1")]
    assert all(e.meta["controller"].endswith("train_r0/controller.pt") for e in policy)
    # Each kind of episode as long as asked: 12 s of PID exploration, 8 s of the learnt policy.
    for kind, seconds in (("pid", 12), ("policy1", 8)):
        steps = int(seconds / STEP_S)
        assert {len(e) for e in episodes if e.name.startswith(kind)} <= {steps, steps + 1}
    assert len(policy) == 3  # 0.4 minutes in 8 s episodes
    # Holds of 1.5 to 4.5 s (--policy-goal-seconds 3): every 8 s episode of the policy has more than one goal.
    assert all(len(np.unique(e.goal, axis=0)) >= 2 for e in policy)
    # Model, then controller iterations; the second round goes on from the first's model for a third as many
    # (--round-fraction 0.33) model iterations, and trains a fresh policy and critic for as many controller
    # iterations (warm_agent).
    tiny = load_config("mocapvel", "tiny")
    assert not tiny.warm_agent
    for r, iterations in ((0, 30 + tiny.agent_iterations), (1, 10 + tiny.agent_iterations)):
        log = [json.loads(line) for line in (out / f"train_r{r}" / "train_log.jsonl").read_text().splitlines()]
        assert log and log[-1]["iteration"] == iterations
    second = torch.load(out / "train_r1" / "checkpoint.pt", weights_only=True)
    assert json.loads(second["config"])["kl_warmup"] == 1  # a later round's KL is at full weight at once
    # Each round's controller flew the drawn pair; the one kept is published with the data it was trained on.
    selection = json.loads((out / "selection.json").read_text())
    assert set(selection["rounds"]) == {"0", "1"} and all(s["flights"] == 1 for s in selection["rounds"].values())
    chosen = selection["chosen"]
    published = torch.load(out / "models" / "mocapvel-yaw-off.pt", weights_only=True)
    kept = torch.load(out / f"train_r{chosen}" / "controller.pt", weights_only=True)
    assert all(torch.equal(published["policy"][k], v) for k, v in kept["policy"].items())
    trained_on = [e for e in episodes if e.name.startswith("pid") or chosen == 1]
    assert published["provenance"]["round"] == chosen
    assert published["provenance"]["model_steps"] == sum(len(e) for e in trained_on)
    assert "reproduce" in published["provenance"]["command"]
    for name, trim in (("eval_learnt", "auto"), ("eval_learnt_trim_off", "off"), ("eval_pid", None)):
        report = (out / name / "report.md").read_text()
        row = "| MocapVel |" if trim is not None else "| PID on the mocap (MocapVel drone) |"
        assert row in report and (trim is None) == ("Goal trim" not in report)
        assert trim is None or f"Goal trim: `{trim}`" in report
    stages = json.loads((out / "stages.json").read_text())
    assert list(stages) == ["collect_pid", "train_r0", "collect_r1", "train_r1", "select", "evaluate"]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and again.stdout.count("done earlier") == 6  # nothing is redone


def test_a_learnt_round_whose_training_diverges_ends_the_rounds_and_the_row_flies_the_rounds_before(
    tmp_path, monkeypatch
):
    """Round 1's training stops on a NaN (as the paper preset's Mocap row with yaw does at round 2): the row
    goes on without it, and every stage after says why it has nothing to do."""
    scenario = tmp_path / "one.toml"
    scenario.write_text(ONE_PAIR)
    out = tmp_path / "run"

    def train_diverging_in_round_1(cfg, data, out_dir, warm_start=None):
        if out_dir.name == "train_r1":
            raise TrainingDiverged("iteration 3: loss term 'kl_z' is nan; stopped before updating")
        return train(cfg, data, out_dir, warm_start=warm_start)

    monkeypatch.setattr(pipeline, "train", train_diverging_in_round_1)
    argv = ["reproduce", "--out", str(out), "--pid-minutes", "0.4", "--total-minutes", "0.8", "--rounds", "2",
            "--iterations", "20", "--preset", "tiny", "--episode-seconds", "12", "--policy-episode-seconds", "8",
            "--policy-goal-seconds", "3", "--scenarios", str(scenario), "--select-pairs", "1",
            "--workers", "1"]  # fmt: skip
    assert cli.main(argv) == 0
    assert json.loads((out / "train_r1" / "diverged.json").read_text())["error"].startswith("iteration 3: loss")
    assert {e.name.split("-")[0] for e in load_folder(out / "data")} == {"pid", "policy1"}  # no round-2 flights
    assert not (out / "train_r2").exists()
    selection = json.loads((out / "selection.json").read_text())
    assert set(selection["rounds"]) == {"0"} and selection["chosen"] == 0 and set(selection["diverged"]) == {"1"}
    assert torch.load(out / "models" / "mocapvel-yaw-off.pt", weights_only=True)["provenance"]["round"] == 0
    assert (out / "eval_learnt_policy_alone" / "report.md").exists()
    stages = ["collect_pid", "train_r0", "collect_r1", "train_r1", "collect_r2", "train_r2", "select", "evaluate"]
    assert list(json.loads((out / "stages.json").read_text())) == stages


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    seconds=st.floats(5.0, 120.0),
    hold=st.floats(1.0, 5.0),
)
def test_a_goal_schedule_covers_the_flight_with_scenario_like_goals(seed, seconds, hold):
    schedule = GoalSchedule.draw(np.random.default_rng(seed), seconds, hold)
    change, goals = schedule.change_s, schedule.goals
    assert change[0] == 0.0 and len(goals) == len(change)
    holds = np.diff(change)
    assert np.all((holds >= 0.5 * hold) & (holds <= 1.5 * hold))
    assert change[-1] < seconds <= change[-1] + 1.5 * hold  # the last goal holds to the end, none beyond it
    assert np.all(np.abs(goals[:, :2]) <= GOAL_XY_M)
    assert set(np.round(goals[:, 2] - HOVER_HEIGHT_M, 6)) <= {0.0, 0.3}  # over a marker on the floor or the box
    assert np.all(goals[:, 3:] == [1, 0, 0, 0])  # the scenarios' fixed goal yaw
    for k, (t0, goal) in enumerate(zip(change, goals, strict=True)):
        t1 = change[k + 1] if k + 1 < len(change) else seconds
        assert all(np.array_equal(schedule(t), goal) for t in (t0, (t0 + t1) / 2, np.nextafter(t1, t0)))


def test_a_goal_that_moves_is_flown_recorded_and_shown_by_the_marker(tmp_path):
    """The PID flying to the goal (controller "pid") with a new goal every 5 s or so: each step records the
    goal it was flown to, the mocap sees the marker moved under it, and the drone flies to each one, and
    reaches those it has 4 s for."""
    collect(tmp_path, "mocapvel", 0.25, controller="pid", episode_seconds=15.0, seed=2, goal_seconds=5.0)
    (ep,) = load_folder(tmp_path)
    changes = np.flatnonzero(np.any(np.diff(ep.goal, axis=0) != 0, axis=1)) + 1
    assert len(changes) >= 2
    marker = ep.raw["goal"]  # (time, x, y, z, qw, qx, qy, qz) as the mocap delivered it, on the loop's clock
    marker[:, 0] -= ep.meta["t0_s"]
    for start, stop in zip([0, *changes], [*changes, len(ep)], strict=True):
        goal = ep.goal[start]
        assert np.all(ep.goal[start:stop] == goal)
        shown = marker[(marker[:, 0] > ep.t_s[start] + 0.1) & (marker[:, 0] <= ep.t_s[stop - 1])]
        assert len(shown) and np.allclose(shown[:, 1:4], goal[:3] - [0, 0, HOVER_HEIGHT_M], atol=0.01)
        distance = np.linalg.norm(ep.position[start:stop] - goal[:3], axis=1)
        assert distance[-1] < distance[0] - 0.2  # flown towards (here each goal lies a metre or more from the last)
        if (stop - start) * STEP_S >= 4.0:
            assert distance.min() < 0.3, (goal, distance.min())


def test_a_data_folder_never_mixes_configurations(tmp_path):
    collect(tmp_path, "mocapvel", 0.1, episode_seconds=6.0)
    with pytest.raises(ValueError, match=r"configuration\(s\) \['mocapvel'\]"):
        collect(tmp_path, "mocap", 0.1, episode_seconds=6.0)


def test_episodes_flown_in_worker_processes_are_those_flown_in_one(tmp_path):
    """Each episode's flight hangs on its job alone, so two processes record the same data, bit for bit; and a
    collection resumed with workers flies only the missing episodes."""
    collect(tmp_path / "one", "mocapvel", 0.3, episode_seconds=6.0, seed=4)
    collect(tmp_path / "two", "mocapvel", 0.2, episode_seconds=6.0, seed=4, workers=2)
    summary = collect(tmp_path / "two", "mocapvel", 0.3, episode_seconds=6.0, seed=4, workers=2)
    assert (summary.written, summary.indexed) == (1, 3)
    one, two = load_folder(tmp_path / "one"), load_folder(tmp_path / "two")
    assert [e.name for e in one] == [e.name for e in two] and len(one) == 3
    for a, b in zip(one, two, strict=True):
        assert a.meta == b.meta
        for key in ("t_s", "obs", "actions", "goal", "position", "velocity", "yaw", "reward"):
            assert getattr(a, key).tobytes() == getattr(b, key).tobytes(), (a.name, key)
        assert a.raw.keys() == b.raw.keys()
        assert all(a.raw[k].tobytes() == b.raw[k].tobytes() for k in a.raw)
    assert len({e.position.tobytes() for e in one}) == 3  # three different flights, not one thrice


class DiesInFlight:
    """A controller whose process dies as the flight starts, as a worker killed by the OOM killer would."""

    def reset(self, goal) -> None:
        os._exit(9)


def test_a_worker_that_dies_stops_the_collection_with_a_clear_error_and_nothing_half_written(tmp_path):
    with pytest.raises(ChildProcessError, match=r"a worker process died.*running the collection again"):
        collect(tmp_path, "mocapvel", 0.2, controller="test_reproduce:DiesInFlight", episode_seconds=6.0, workers=2)
    assert not list(tmp_path.glob("*.npz")) and not (tmp_path / "index.json").exists()


def test_the_round_kept_succeeds_most_then_hits_fewest_walls_then_settles_closest():
    def score(successes, wall_hits, error):
        return {"successes": successes, "flights": 12, "wall_hits": wall_hits, "final_error_cm": error}

    assert best_round({0: score(8, 0, 5.0), 1: score(11, 3, 20.0), 2: score(10, 0, 2.0)}) == 1
    assert best_round({0: score(11, 1, 5.0), 1: score(11, 0, 20.0)}) == 1
    assert best_round({0: score(11, 0, 5.0), 1: score(11, 0, 20.0), 2: score(11, 0, 5.0)}) == 2
    assert best_round({0: score(0, 4, None), 1: score(0, 4, None)}) == 1


def test_a_published_round_counts_only_the_data_it_was_trained_on(tmp_path):
    """Round r trained on the PID episodes and rounds 1..r's: round 0's file must not count round 1's flights."""
    data = tmp_path / "data"
    for name in ("pid-e0000", "pid-e0001", "policy1-e0000", "policy2-e0000"):
        save_episode(replace(flight(name, steps=20 + len(name)), name=name, config="mocapvel"), data)
    torch.save({"policy": {}}, tmp_path / "controller.pt")
    for round_, kinds in ((0, ("pid",)), (1, ("pid", "policy1")), (2, ("pid", "policy1", "policy2"))):
        publish(tmp_path / "controller.pt", tmp_path / f"r{round_}.pt", data, "flyhil reproduce", round_)
        provenance = torch.load(tmp_path / f"r{round_}.pt", weights_only=True)["provenance"]
        steps = sum(len(e) for e in load_folder(data) if e.name.split("-")[0] in kinds)
        assert (provenance["round"], provenance["model_steps"]) == (round_, steps)
