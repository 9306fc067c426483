"""Training: bad data named by episode, a NaN loss stopping the run with the last good checkpoint kept, resume
equal to an uninterrupted run, goal relabelling, configs, and the `flyhil train` command's outputs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

import learner.training.train as train_mod
from learner.model.inputs import DataConfig, goal_yaw
from learner.model.reward import reward
from learner.onboard.controller import load_controller
from learner.onboard.episode import EpisodeError, save_episode
from learner.onboard.recorder import code_version
from learner.training.presets import parse_set
from learner.training.synthetic import flight, flights
from learner.training.train import TrainingDiverged, load_config, train
from learner.training.windows import Windows, split_episodes

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture
def data(tmp_path):
    folder = tmp_path / "data"
    for ep in flights(3, steps=120):
        save_episode(ep, folder)
    return folder


def tiny(**over):
    return load_config("mocapvel", "tiny", {"iterations": 30, "checkpoint_every": 10, "eval_every": 10, **over})


def corrupt(folder, name, **arrays):
    """Rewrite one saved episode's arrays behind the recorder's back (save_episode refuses bad data)."""
    path = folder / f"{name}.npz"
    with np.load(path) as z:
        content = {k: z[k] for k in z.files}
    content.update(arrays)
    np.savez_compressed(path, **content)


def test_bad_data_is_rejected_with_the_episodes_name(data, tmp_path):
    obs = np.load(data / "synthetic001.npz")["obs"].copy()
    obs[17, 2] = np.nan
    corrupt(data, "synthetic001", obs=obs)
    with pytest.raises(EpisodeError, match=r"^synthetic001: obs is not finite at step 17"):
        train(tiny(), data, tmp_path / "run", progress=False)
    t_s = np.load(data / "synthetic001.npz")["t_s"].copy()
    t_s[50:] += 1.0
    corrupt(data, "synthetic001", obs=np.nan_to_num(obs), t_s=t_s)
    with pytest.raises(EpisodeError, match=r"^synthetic001: time gap between steps 49 and 50"):
        train(tiny(), data, tmp_path / "run", progress=False)


def test_a_stream_missing_for_the_config_is_named(data, tmp_path):
    cfg = tiny(data={"streams": ["mocap_pose", "lidar"]}, figure_columns=["mocap_pose[0]"])
    with pytest.raises(EpisodeError, match=r"^synthetic000: stream\(s\) \['lidar'\] missing"):
        train(cfg, data, tmp_path / "run", progress=False)


def test_a_nan_loss_stops_training_naming_the_term_and_keeps_the_last_good_checkpoint(data, tmp_path, monkeypatch):
    real, calls = train_mod.model_loss, []

    def poisoned(*args, **kwargs):
        loss, metrics = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 25:
            metrics["kl_s"] = metrics["kl_s"] * float("nan")
            loss = loss + metrics["kl_s"]
        return loss, metrics

    monkeypatch.setattr(train_mod, "model_loss", poisoned)
    run = tmp_path / "run"
    with pytest.raises(TrainingDiverged, match=r"iteration 24: loss term 'kl_s' is nan.*iteration 20\)"):
        train(tiny(), data, run, progress=False)
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert ckpt["iteration"] == 20
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values())
    assert load_controller(run / "controller.pt") is not None
    assert not list(run.glob(".*.tmp"))


def test_resuming_gives_the_same_parameters_as_an_uninterrupted_run(data, tmp_path):
    """Interrupted in the model phase and again in the controller phase."""
    train(tiny(), data, tmp_path / "straight", progress=False)
    train(tiny(iterations=20, agent_iterations=0), data, tmp_path / "resumed", progress=False)
    train(tiny(agent_iterations=7), data, tmp_path / "resumed", progress=False)
    train(tiny(), data, tmp_path / "resumed", progress=False)
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)
    for part in ("model", "policy", "value", "target"):
        for key in a[part]:
            torch.testing.assert_close(a[part][key], b[part][key], rtol=0, atol=0, msg=f"{part}.{key}")
    with pytest.raises(ValueError, match="another config"):
        train(tiny(seed=5), data, tmp_path / "resumed", progress=False)


def log_of(run):
    """A training log's lines less the marks of where it was resumed and with what code."""
    lines = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    return [{k: v for k, v in x.items() if k != "code_version"} for x in lines if "resumed_at" not in x]


def test_a_run_killed_between_a_log_line_and_its_checkpoint_resumes_to_the_same_log(data, tmp_path):
    """The line past the checkpoint is trained again, not repeated, and the model's last figures go on into the
    controller phase's lines as in a run never stopped."""
    train(tiny(agent_iterations=20), data, tmp_path / "straight", progress=False)
    run = tmp_path / "resumed"
    train(tiny(agent_iterations=10), data, run, progress=False)
    with (run / "train_log.jsonl").open("a") as fh:  # written before the kill; its checkpoint never was
        fh.write(json.dumps({"iteration": 50, "elbo": 0.0}) + "\n")
    train(tiny(agent_iterations=20), data, run, progress=False)
    straight = log_of(tmp_path / "straight")
    assert log_of(run)[1:] == straight[1:] and "elbo" in straight[-1] and "value_loss" in straight[-1]


@pytest.mark.parametrize("agent", [{"gamma": 0.5, "policy_lr": 1e-2}, {"action_scale": [0.3, 0.3, 0.3, 0.1]}])
def test_a_run_begun_from_a_shared_model_phase_is_the_run_trained_alone_to_the_bit(data, tmp_path, agent):
    """flyhil ablate's agent-only variants begin where the default preset's model phase ended."""
    base, variant = tiny(agent_start=30), tiny(agent_start=30, agent=agent)
    assert train_mod.model_phase_key(base) == train_mod.model_phase_key(variant) is not None
    train(variant, data, tmp_path / "alone", progress=False)
    train(dataclasses.replace(base, agent_iterations=0), data, tmp_path / "shared", progress=False)
    train_mod.adopt_model_phase(variant, tmp_path / "shared", tmp_path / "adopted")
    train(variant, data, tmp_path / "adopted", progress=False)
    a = torch.load(tmp_path / "alone" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "adopted" / "checkpoint.pt", weights_only=True)
    for part in ("model", "policy", "value", "target"):
        for key in a[part]:
            torch.testing.assert_close(b[part][key], a[part][key], rtol=0, atol=0, msg=f"{part}.{key}")
    assert a["opt_policy"]["param_groups"] == b["opt_policy"]["param_groups"]  # this config's learning rate
    logs = [[json.loads(line) for line in (tmp_path / run / "train_log.jsonl").read_text().splitlines()]
            for run in ("alone", "adopted")]  # fmt: skip
    assert logs[1][0]["model_phase_from"] == "../shared" and logs[1][0]["config"] == logs[0][0]["config"]
    assert log_of(tmp_path / "adopted")[1:] == log_of(tmp_path / "alone")[1:]  # the model phase's lines and the agent's


def test_a_model_phase_is_shared_only_where_nothing_in_it_differs(data, tmp_path):
    base = tiny(agent_start=30)
    key = train_mod.model_phase_key
    assert key(tiny()) is None  # tiny's agent trains inside its model phase
    assert key(tiny(agent_start=30, agent={"knots": 2})) != key(base)  # its policy takes other draws at its start
    assert key(tiny(agent_start=30, model_lr=1e-2)) != key(base)
    assert key(tiny(agent_start=30, iterations=40)) != key(base)
    train(dataclasses.replace(base, agent_iterations=0), data, tmp_path / "shared", progress=False)
    with pytest.raises(ValueError, match="another model phase"):
        train_mod.adopt_model_phase(tiny(agent_start=30, model_lr=1e-2), tmp_path / "shared", tmp_path / "a")
    train(base, data, tmp_path / "shared", progress=False)  # on into its controller phase
    with pytest.raises(ValueError, match="not the end of its model phase"):
        train_mod.adopt_model_phase(base, tmp_path / "shared", tmp_path / "b")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    assert key(tiny(agent_start=30, device="cuda")) is None  # not reproducible to the bit


def test_a_model_phase_is_adopted_only_by_a_config_whose_agent_began_the_same(data, tmp_path, monkeypatch):
    """Same draws, other values (as a new initialisation option would give): the key alone cannot tell."""
    base = tiny(agent_start=30)
    train(dataclasses.replace(base, agent_iterations=0), data, tmp_path / "shared", progress=False)
    real = train_mod.agent_parts

    def zero_critic(cfg):
        policy, value = real(cfg)
        torch.nn.init.zeros_(list(value.parameters())[-1])
        return policy, value

    monkeypatch.setattr(train_mod, "agent_parts", zero_critic)
    assert train_mod.model_phase_key(base) is not None
    with pytest.raises(ValueError, match="began otherwise than this config's"):
        train_mod.adopt_model_phase(base, tmp_path / "shared", tmp_path / "a")
    assert not (tmp_path / "a").exists()


def test_the_controller_phase_fits_the_reward_head_then_trains_the_agent_on_the_frozen_filter(data, tmp_path):
    run = tmp_path / "run"
    train(tiny(agent_iterations=0), data, run, progress=False)
    before = torch.load(run / "checkpoint.pt", weights_only=True)
    train(tiny(), data, run, progress=False)
    after = torch.load(run / "checkpoint.pt", weights_only=True)
    assert after["iteration"] == 30 + 20
    # The log names the code that began the run and the code that resumed it, at the iteration it went on from.
    log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    marks = [
        (x["iteration"], x.get("code_version", x.get("resumed_at"))) for x in log if "config" in x or "resumed_at" in x
    ]
    assert marks == [(0, code_version()), (30, code_version())]
    for key in before["model"]:  # the filter and decoder stay as the model phase left them
        if not key.startswith("reward."):
            torch.testing.assert_close(before["model"][key], after["model"][key], rtol=0, atol=0, msg=key)
    assert any(not torch.equal(before["model"][k], after["model"][k]) for k in before["model"] if "reward." in k)
    assert {"reward_fit_rmse_near", "reward_fit_rmse_far"} <= set(log[-1])
    for part in ("policy", "value", "target"):
        assert any(not torch.equal(before[part][k], after[part][k]) for k in before[part]), part
    with pytest.raises(ValueError, match="controller phase began after 30 model iterations"):
        train(tiny(iterations=40), data, run, progress=False)


@pytest.mark.parametrize("yaw_enabled", [False, True])
def test_with_yaw_disabled_the_policy_never_commands_yaw(tmp_path, yaw_enabled):
    # The drone holds yaw at centre then (CommandShaper); imagined flights and the onboard policy must too.
    folder = tmp_path / "data"
    for ep in flights(3, steps=120):
        save_episode(dataclasses.replace(ep, yaw_enabled=yaw_enabled), folder)
    train(tiny(), folder, tmp_path / "run", progress=False)
    policy = load_controller(tmp_path / "run" / "controller.pt").policy
    state = torch.randn(64, policy.net[0].in_features - 2 * 8 * 4 - 5)
    actions = policy(state, torch.rand(64, 2, 8, 4) * 2 - 1, torch.randn(64, 5))
    assert (actions[..., 2].abs().max() > 0) == yaw_enabled
    assert actions[..., [0, 1, 3]].abs().max() > 0


@pytest.mark.parametrize("warm_agent", [True, False])
def test_a_warm_started_run_goes_on_from_the_other_runs_networks(data, tmp_path, warm_agent):
    train(tiny(), data, tmp_path / "first", progress=False)
    train(tiny(iterations=1, agent_iterations=0, warm_agent=warm_agent), data, tmp_path / "next", progress=False,
          warm_start=tmp_path / "first" / "checkpoint.pt")  # fmt: skip
    first = torch.load(tmp_path / "first" / "checkpoint.pt", weights_only=True)
    after = torch.load(tmp_path / "next" / "checkpoint.pt", weights_only=True)
    assert after["iteration"] == 1
    # One model iteration, before agent_start: the policy is the first run's, or with warm_agent false a fresh
    # one (a fresh run's policy: the same seed draws the same initial weights).
    fresh = torch.load(tmp_path / "first" / "checkpoint.pt", weights_only=True) if warm_agent else None
    if not warm_agent:
        train(tiny(iterations=1, agent_iterations=0), data, tmp_path / "fresh", progress=False)
        fresh = torch.load(tmp_path / "fresh" / "checkpoint.pt", weights_only=True)
    for key in first["policy"]:
        torch.testing.assert_close(fresh["policy"][key], after["policy"][key], rtol=0, atol=0)
    assert warm_agent or any(not torch.equal(first["policy"][k], after["policy"][k]) for k in first["policy"])
    moved = [float((first["model"][k] - after["model"][k]).abs().max()) for k in first["model"]]
    assert 0 < max(moved) < 0.1  # one Adam step from the first run's model, not a fresh one


@pytest.mark.parametrize("head", ["readout", "mlp"])
def test_the_reward_fit_brings_the_heads_error_near_the_goal_down(head):
    """Latents that carry position and velocity exactly: what is left is the head's own error, near and far."""
    vld = {"reward_head": head, "relative_goal": head == "readout", "relative_yaw": head == "readout"}
    cfg = tiny(reward_iterations=800, reward_batch=256, model_lr=3e-3, vld=vld)
    rng = np.random.default_rng(0)
    n = 4000
    truth = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.3, 1.6, n), rng.normal(0, 0.3, (n, 3)), np.zeros(n)]
    truth = truth.astype(np.float32)
    pool = {
        "z": torch.from_numpy(np.c_[truth[:, :3] / 2, truth[:, 3:6] / 2].astype(np.float32)),
        "a": torch.zeros(n, 32),
        "truth": torch.from_numpy(truth),
        "goal_quat": torch.tensor([[1.0, 0, 0, 0]]).expand(n, 4),
    }
    torch.manual_seed(0)
    model = train_mod.VLD(cfg.vld, 3, train_mod.ACT_DIM, train_mod.GOAL_DIM)
    untrained = train_mod.fit_reward(model, pool, tiny(reward_iterations=0, vld=vld), np.random.default_rng(1), False)
    fitted = train_mod.fit_reward(model, pool, cfg, np.random.default_rng(1), False)
    assert fitted["reward_fit_rmse_near"] < 0.25 * untrained["reward_fit_rmse_near"], (untrained, fitted)
    assert fitted["reward_fit_rmse_far"] < 0.25 * untrained["reward_fit_rmse_far"]


def test_relabelled_goals_come_with_the_reward_recomputed_from_the_truth():
    ep = flight("r", steps=80, seed=1)
    cfg = DataConfig(window=20, relabel_prob=1.0)
    batch = Windows([ep], cfg).sample(16, np.random.default_rng(0))
    for w in range(16):
        goal_pos = batch["goal"][w, :, :3] * cfg.goal_scale
        assert np.ptp(goal_pos, axis=0).max() == 0  # one goal per window
        start = int(np.argmin(np.abs(ep.obs - batch["x"][w, 0]).sum(1)))
        sl = slice(start, start + 20)
        expected = reward(ep.position[sl], goal_pos, ep.yaw[sl], goal_yaw(ep.goal[sl]), ep.velocity[sl],
                          ep.actions[sl], ep.yaw_enabled)  # fmt: skip
        np.testing.assert_allclose(batch["r"][w], expected, rtol=1e-5, atol=1e-5)
        assert not np.allclose(batch["r"][w], ep.reward[sl])
        # The control that drives each step and the committed pair, as the module docstring says.
        np.testing.assert_array_equal(batch["a"][w], ep.actions[sl].reshape(20, 32))
        np.testing.assert_array_equal(batch["prev"][w], ep.actions[start - 1 : start + 19].reshape(20, 32))
        np.testing.assert_array_equal(batch["u"][w], batch["prev"][w])  # action_delay 1, the default


def test_near_goals_lie_within_reach_of_their_start_and_the_rest_fill_the_goal_box():
    rng = np.random.default_rng(0)
    n, data = 2000, DataConfig()
    truth = np.c_[rng.uniform(data.goal_low, data.goal_high, (n, 3)), np.zeros((n, 4))].astype(np.float32)
    index = torch.arange(n, dtype=torch.float32)[:, None].expand(n, 6)  # z tells which pool state was drawn
    pool = {"z": index, "s": torch.zeros(n, 4), "committed": torch.zeros(n, 2, 8, 4),
            "truth": torch.from_numpy(truth), "goal_yaw": torch.tensor([[1.0, 0.0]]).expand(n, 2)}  # fmt: skip
    starts = train_mod.pool_starts(pool, 400, np.random.default_rng(1), data, near_fraction=0.5)
    goal = starts["goal"][:, :3].numpy() * data.goal_scale
    assert np.all(goal >= np.array(data.goal_low) - 1e-6) and np.all(goal <= np.array(data.goal_high) + 1e-6)
    distance = np.linalg.norm(goal - truth[starts["z"][:, 0].long().numpy(), :3], axis=1)
    assert np.all(distance[:200] <= data.near_goal_m + 1e-5)  # the near half
    assert np.median(distance[200:]) > 1.5 * data.near_goal_m  # the uniform half: most of a metre away


def test_configs_are_typed_and_a_typo_is_an_error(tmp_path):
    (tmp_path / "c.toml").write_text("seed = 3\n[agent]\nhorizon = 5\n")
    cfg = load_config("mocap", f"default,{tmp_path / 'c.toml'}")
    assert cfg.seed == 3 and cfg.agent.horizon == 5 and cfg.vld.init_encoder == "rnn"
    assert cfg.model_batch == 64 and cfg.agent.batch == 128  # the paper's table
    assert train_mod.TrainConfig().agent.gamma == 0.95 and cfg.agent.gamma == 0.9  # the paper's; the harness's
    (tmp_path / "bad.toml").write_text("[agent]\nhorizn = 5\n")
    with pytest.raises(ValueError, match=r"unknown key.*horizn"):
        load_config("mocapvel", f"default,{tmp_path / 'bad.toml'}")
    with pytest.raises(ValueError, match=r"unknown key.*horizn"):
        load_config("mocapvel", overrides=parse_set(["agent.horizn=5"]))
    with pytest.raises(ValueError, match="neither one of"):
        load_config("mocapvel", "nonsense")
    with pytest.raises(ValueError, match="configuration 'nonsense'"):
        load_config("nonsense")
    assert load_config("mocapvel", overrides=parse_set(["agent.horizon=7", "vld.init_encoder=rnn"])).agent.horizon == 7


def test_flyhil_train_writes_checkpoints_log_and_figure(data, tmp_path, capsys):
    from harness.cli import main

    out = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--data",
                str(data),
                "--preset",
                "tiny",
                "--out",
                str(out),
                "--iterations",
                "25",
                "--agent-iterations",
                "5",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    for name in ("elbo", "kl_z", "kl_s", "reward", "pred_1step_mse", "pred_10step_mse", "value_loss"):
        assert name in printed
    lines = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert lines[0]["alignment"]["best_delay"] == 0 and lines[-1]["iteration"] == 30
    assert "imagined_return" in lines[-1]
    assert (out / "model_predictions.png").stat().st_size > 10_000
    assert (out / "checkpoint.pt").is_file() and (out / "controller.pt").is_file()


@pytest.mark.slow
def test_training_on_synthetic_flights_learns_to_predict(tmp_path):
    """End to end at the mocapvel sizes: held-out 1-step predictions end far better than the data's spread."""
    folder = tmp_path / "data"
    for ep in flights(6, steps=400, seed=50):
        save_episode(ep, folder)
    cfg = load_config(
        "mocapvel", overrides={"iterations": 400, "agent_start": 300, "agent_iterations": 100, "eval_every": 400}
    )
    metrics = train(cfg, folder, tmp_path / "run", progress=False)
    _, held_out = split_episodes(flights(6, steps=400, seed=50), cfg.data.val_fraction, cfg.seed)
    spread = float(np.var(np.concatenate(Windows(held_out, cfg.data).x), axis=0).mean())
    assert metrics["pred_1step_mse"] < 0.25 * spread, (metrics["pred_1step_mse"], spread)
    assert np.isfinite(metrics["imagined_return"]) and np.isfinite(metrics["value_loss"])
