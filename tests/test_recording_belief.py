"""Recordings that show what the drone believed (issue 32): short flights of committed controllers, read back with
rerun's own reader (rerun.chunk.RrdReader, through harness.recording.read_recording), each entity's presence and
the timeline checked; a recorded flight flies as one not recorded; fault events; `flyhil collect --record`."""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import numpy as np
import pytest
import rerun as rr

from harness.evaluate import plan, run_job
from harness.recording import FlightRecording, read_recording
from harness.scenarios import load_scenario
from learner.timing import STEP_S

SECONDS = 3.0
TRUTH = ["world/cage", "world/cage/foil", "world/drone", "world/drone/body", "world/trail", "world/goal",
         "commands/roll", "commands/pitch", "commands/yaw", "commands/throttle", "actions/flown",
         "error/position_m", "error/yaw_deg", "notes"]  # fmt: skip
LOOP = ["loop/stream_age_ms", "loop/stale", "loop/safe_mode", "loop/late_ms", "loop/missed_deadlines"]
BELIEF = ["world/belief/drone", "world/belief/drone/body", "world/belief/error", "world/belief/goal_seen",
          "world/belief/imagined/mean", "world/belief/imagined/samples",
          *[f"belief/{q}/{a}" for q in ("position", "velocity", "goal") for a in "xyz"],
          "belief/yaw_deg", "belief/error/position_m", "belief/error/velocity_mps", "belief/error/yaw_deg",
          "belief/relative_goal", "belief/imagined/spread_m", "belief/imagined/z_spread", "belief/latent/z_norm",
          "belief/latent/s_norm", "trim/offset_m", "trim/gate", "trim/position_error_m"]  # fmt: skip
TOF = ["world/tof/measured", "world/tof/true", "tof/measured_m", "tof/true_m", "tof/status"]


def job(controller: str, config: str, out) -> object:
    scenario = load_scenario("scenarios/fly_to_marker.toml")
    first = plan(scenario, ["yaw_off"], [config], controller, 1, 0, str(out))[0]
    return replace(first, time_limit_s=SECONDS)


def flight_times(d: dict, entity: str) -> np.ndarray:
    return np.array(d[entity]["flight_time"])


def check_timeline(d: dict) -> np.ndarray:
    """Every per-step entity on the truth's 72 ms steps, from 0 to the time limit; returns those steps."""
    steps = flight_times(d, "world/drone")
    assert steps[0] == 0.0 and steps[-1] <= SECONDS + 1e-9
    np.testing.assert_allclose(np.diff(steps), STEP_S, atol=1e-6)
    for entity, cols in d.items():
        if "flight_time" not in cols or entity in ("actions/flown", "events"):
            continue
        t = np.array(cols["flight_time"])
        assert np.all(np.diff(t) > 0), entity
        assert np.all(np.isin(np.round(t, 6), np.round(steps, 6))), f"{entity} off the truth's steps"
    ticks = flight_times(d, "actions/flown")  # the 8 sub-actions of each step, 9 ms apart
    assert len(ticks) == 8 * len(steps)
    np.testing.assert_allclose(
        ticks.reshape(-1, 8) - steps[:, None], np.tile(0.009 * np.arange(8), (len(steps), 1)), atol=1e-6
    )
    return steps


@pytest.fixture(scope="module")
def lidarvel(tmp_path_factory):
    out = tmp_path_factory.mktemp("lidarvel")
    result = run_job(job("models/lidarvel-yaw-off.pt", "lidarvel", out))
    assert not result.error
    return result, read_recording(result.recording)


@pytest.fixture(scope="module")
def mocap(tmp_path_factory):
    out = tmp_path_factory.mktemp("mocap")
    recorded = run_job(job("models/mocap-yaw-off.pt", "mocap", out))
    plain = run_job(replace(job("models/mocap-yaw-off.pt", "mocap", out), record_dir=None))
    assert not recorded.error
    return recorded, plain, read_recording(recorded.recording)


def test_lidarvel_recording_shows_belief_tof_and_loop(lidarvel):
    result, d = lidarvel
    missing = [e for e in TRUTH + LOOP + BELIEF + TOF + ["world/belief/tof_fix"] if e not in d]
    assert not missing
    steps = check_timeline(d)
    belief = flight_times(d, "world/belief/drone")
    assert 0 < len(belief) < len(steps)  # not in the filter's initial window
    fans = flight_times(d, "world/belief/imagined/samples")
    np.testing.assert_allclose(np.diff(fans), 7 * STEP_S, atol=1e-6)  # every 7 steps
    strips = d["world/belief/imagined/samples"]["LineStrips3D:strips"][0]
    assert len(strips) == 4 and len(strips[0]) == 25 + 1  # 4 samples over the model's 25-step horizon
    assert len(d["world/belief/imagined/mean"]["LineStrips3D:strips"][0][0]) == 26
    truth, seen = np.array(d["belief/position/x"]["Scalars:scalars"]).T
    assert np.all(np.isfinite(truth)) and np.all(np.isfinite(seen))
    for entity in ("tof/measured_m", "tof/true_m", "tof/status"):
        assert all(len(row) == 24 for row in d[entity]["Scalars:scalars"])
    assert all(len(row) == 24 for row in d["world/tof/measured"]["Arrows3D:vectors"])
    true = np.array(d["tof/true_m"]["Scalars:scalars"])
    assert np.all((true > 0) & (true < 6))
    assert set(np.unique(d["tof/status"]["Scalars:scalars"])) <= {-1, 0, 1, 2, 4, 7, 255, 5, 3, 9, 10, 11, 12, 13, 6}
    assert len(d["loop/stream_age_ms"]["Scalars:scalars"][0]) == 6  # the configuration's streams
    notes = d["notes"]["TextDocument:text"][0][0]
    assert "trim source: tof" in notes and "LearntController" in notes
    assert set(np.ravel(d["trim/gate"]["Scalars:scalars"])) <= {0.0, 1.0}
    assert not [e for e in d.get("events", {}).get("TextLog:text", []) if "recording stopped" in e[0]]
    reader = rr.chunk.RrdReader(result.recording)
    (blueprint,) = reader.blueprints()  # saved with the recording, for its application: it opens with it
    assert blueprint.application_id == reader.recordings()[0].application_id == "flyhil"
    views = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            views.update(v[0] for v in batch.column("ViewBlueprint:display_name").to_pylist())
    assert {"cage: truth and belief", "error to the goal", "belief error (read-out - truth)",
            "position: truth vs belief"} <= views  # fmt: skip


def test_mocap_recording_shows_belief_and_trim(mocap):
    _, _, d = mocap
    missing = [e for e in TRUTH + LOOP + BELIEF if e not in d]
    assert not missing
    assert not [e for e in d if e.startswith("world/tof") or e.startswith("tof/")]
    assert "world/belief/tof_fix" not in d
    check_timeline(d)
    notes = d["notes"]["TextDocument:text"][0][0]
    assert "trim source: mocap" in notes
    # The trim moves only while its gate is open; the goal seen is the goal less the trim.
    trim = np.array(d["trim/offset_m"]["Scalars:scalars"])
    gate = np.ravel(d["trim/gate"]["Scalars:scalars"])
    moved = np.any(np.diff(trim, axis=0) != 0, axis=1)
    assert np.all(gate[1:][moved] == 1.0)
    goal, seen = np.array(d["belief/goal/x"]["Scalars:scalars"]).T
    np.testing.assert_allclose(goal - seen, trim[:, 0], atol=1e-9)
    # The trim's measured position is the mocap's: within millimetres of the truth.
    err = np.ravel(d["trim/position_error_m"]["Scalars:scalars"])
    assert np.nanmax(err) < 0.05


def test_a_recorded_flight_flies_as_one_not_recorded(mocap):
    recorded, plain, _ = mocap
    a, b = asdict(recorded), asdict(plain)
    assert a.pop("recording") and not b.pop("recording")
    assert a == b


def test_faults_and_missed_deadlines_are_events(tmp_path):
    from harness.faults import parse_fault
    from harness.flight import fly
    from harness.sim import Start
    from learner.onboard.loop import LoopConfig

    faults = [parse_fault({"kind": "loop_overrun", "start_s": 1.0, "duration_s": 0.5, "severity": 0.02})]
    rec = FlightRecording("faults", faults=faults)
    goal = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    fly("pid", LoopConfig(config="mocapvel"), Start(position_m=(0.0, 0.0, None)), goal, 2.5, seed=3, land=False,
        faults=faults, **rec.hooks())  # fmt: skip
    rec.save(tmp_path / "faults.rrd")
    d = read_recording(tmp_path / "faults.rrd")
    assert "world/belief/drone" not in d and "loop/faults_active" in d
    check = {text[0]: t for t, text in zip(d["events"]["flight_time"], d["events"]["TextLog:text"], strict=True)}
    assert math.isclose(check["fault loop_overrun starts, how late a 72 ms cycle's action goes out, s 0.02"], 1.0)
    assert math.isclose(check["fault loop_overrun ends"], 1.5)
    missed = [t for text, t in check.items() if text.startswith("missed deadline")]
    assert missed and all(1.0 - 1e-9 <= t < 1.5 + STEP_S for t in missed)
    active = dict(zip(d["loop/faults_active"]["flight_time"], np.ravel(d["loop/faults_active"]["Scalars:scalars"]),
                      strict=True))  # fmt: skip
    assert active[min(active, key=lambda t: abs(t - 1.224))] == 1.0 and active[0.0] == 0.0
    late = np.ravel(d["loop/late_ms"]["Scalars:scalars"])
    assert late.max() >= 20.0 - 1e-6


def test_a_model_without_readout_is_recorded_with_a_note(tmp_path):
    """A paper-preset-like model (reward_head "mlp", no relative goal) has no readout in its checkpoint: no ghost,
    a note, and the filtered state and the imagined fan through what exists."""
    import dataclasses

    import torch

    from harness.flight import fly
    from harness.sim import Start
    from learner.model.agent import Policy
    from learner.model.checkpoint import load_parts, save_controller
    from learner.model.inputs import ACT_DIM, GOAL_DIM
    from learner.model.vld import Filter
    from learner.onboard.loop import LoopConfig

    parts = load_parts("models/mocap-yaw-off.pt")
    cfg = dataclasses.replace(parts.filter.cfg, reward_head="mlp", relative_goal=False, relative_yaw=False)
    torch.manual_seed(0)
    filt = Filter(cfg, parts.filter.obs_dim, ACT_DIM)
    filt.load_state_dict(parts.filter.state_dict())
    policy = Policy(cfg.z_dim + cfg.s_dim, GOAL_DIM, parts.policy.cfg)
    save_controller(tmp_path / "paper.pt", filt, policy, parts.data, parts.obs_slices, step=0)
    rec = FlightRecording("paper")
    goal = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    fly(str(tmp_path / "paper.pt"), LoopConfig(config="mocap"), Start(position_m=(0.0, 0.0, None)), goal, 1.5,
        seed=0, land=False, **rec.hooks())  # fmt: skip
    rec.save(tmp_path / "paper.rrd")
    d = read_recording(tmp_path / "paper.rrd")
    assert not [e for e in d if e.startswith("world/belief/drone") or e.startswith("world/belief/imagined")]
    for entity in ("belief/latent/z_norm", "belief/imagined/z_spread", "trim/offset_m", "belief/goal/x"):
        assert entity in d
    texts = [t[0] for t in d["events"]["TextLog:text"]]
    assert any("no readout" in t for t in texts)


def test_collect_records_episodes_and_keeps_their_data(tmp_path):
    from harness.collection import collect
    from learner.onboard.episode import load_episode, read_index

    collect(tmp_path / "plain", "mocapvel", 5 / 60, episode_seconds=5)
    collect(tmp_path / "recorded", "mocapvel", 5 / 60, episode_seconds=5, record_dir=tmp_path / "rrd")
    name = next(iter(read_index(tmp_path / "plain")))
    plain, recorded = (load_episode(tmp_path / run / f"{name}.npz") for run in ("plain", "recorded"))
    for field in ("t_s", "obs", "actions", "goal", "position", "velocity", "yaw", "reward"):
        np.testing.assert_array_equal(getattr(plain, field), getattr(recorded, field))
    for stream, values in plain.raw.items():
        np.testing.assert_array_equal(values, recorded.raw[stream])
    d = read_recording(tmp_path / "rrd" / f"{name}.rrd")
    assert "world/explore_target" in d and "PidController" in d["notes"]["TextDocument:text"][0][0]
    for entity in TRUTH + LOOP:
        assert entity in d
