"""The onboard controller: the interface's timing, agreement with the training filter for both action delays,
the checkpoint round trip, what the checkpoint holds, and wild inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learner.controller import Controller, LearntController, load_controller, save_controller
from learner.data import ACT_DIM, GOAL_DIM, DataConfig, obs_columns
from learner.mbac import AgentConfig, Policy
from learner.synthetic import flight
from learner.vld import Filter, VLDConfig

VLD_CFG = VLDConfig(z_dim=5, s_dim=3, bases=3, hidden=(16,), init_window=3, h_dim=4)


def controller(delay: int = 0, sample: bool = False, encoder: str = "mlp") -> LearntController:
    torch.manual_seed(0)
    ep = flight("c", steps=10)
    data = DataConfig(action_delay=delay)
    filt = Filter(VLDConfig(**{**VLD_CFG.__dict__, "init_encoder": encoder}), obs_dim=17, act_dim=ACT_DIM)
    policy = Policy(VLD_CFG.z_dim + VLD_CFG.s_dim, GOAL_DIM, AgentConfig(hidden=(16,)))
    return LearntController(filt, policy, data, ep.obs_slices, sample=sample, seed=3)


def fly(ctrl: Controller, steps: int = 12) -> list[np.ndarray]:
    """Replay a recorded flight through the interface, exactly as the onboard loop calls it."""
    ep = flight("replay", steps=steps + 1, seed=2)
    ctrl.reset(ep.goal[0])
    prev = np.zeros((8, 4), np.float32)
    out = []
    for t in range(steps):
        committed = np.stack([prev, ep.actions[t]])  # (actions[t-1], actions[t])
        out.append(ctrl.act(ep.obs[t], committed, ep.goal[t]))
        prev = ep.actions[t]
    return out


def test_the_learnt_controller_satisfies_the_interface():
    ctrl: Controller = controller()
    actions = fly(ctrl)
    assert all(a.shape == (8, 4) and a.dtype == np.float32 for a in actions)
    assert all((a == 0).all() for a in actions[:2])  # the initial window of 3 steps is being gathered
    assert all(np.abs(a).max() <= 1 and np.abs(a).max() > 0 for a in actions[2:])


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("encoder", ["mlp", "rnn"])
def test_the_onboard_filter_matches_the_training_filter(delay, encoder):
    """Step by step, the controller's state equals the training filter run over the same recorded window with
    the model-aligned controls: the onboard loop and the training data agree on which action drives which step."""
    ctrl = controller(delay, encoder=encoder)
    ep = flight("replay", steps=13, seed=2)
    fly(ctrl, steps=12)
    cols = obs_columns(ep.obs_slices, ctrl.data.streams)
    acts = np.concatenate([np.zeros((1, ACT_DIM), np.float32), ep.actions.reshape(-1, ACT_DIM)])  # acts[k] = a[k-1]
    u = acts[1 - delay : 1 - delay + 12]
    with torch.no_grad():
        out = ctrl.filter.run(torch.from_numpy(ep.obs[None, :12, cols]), torch.from_numpy(u[None]), mean_only=True)
    torch.testing.assert_close(ctrl.z, out["z"][:, -1], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ctrl.s, out["s"][:, -1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("sample", [False, True])
def test_checkpoint_round_trip_gives_identical_actions(tmp_path, sample):
    ctrl = controller(delay=1, sample=sample)
    save_controller(tmp_path / "controller.pt", ctrl.filter, ctrl.policy, ctrl.data, ctrl.obs_slices, step=7)
    back = load_controller(tmp_path / "controller.pt", sample=sample, seed=3)
    for a, b in zip(fly(ctrl), fly(back), strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.data.action_delay == 1


def test_the_checkpoint_holds_only_the_onboard_parts(tmp_path):
    ctrl = controller()
    save_controller(tmp_path / "c.pt", ctrl.filter, ctrl.policy, ctrl.data, ctrl.obs_slices, step=0)
    ckpt = torch.load(tmp_path / "c.pt", weights_only=True)
    modules = {k.split(".")[0] for k in ckpt["filter"]}
    assert modules == {"meas", "s_trans", "alpha", "A", "B", "C", "init_head", "init_t"}
    assert not any(word in k for k in (*ckpt, *ckpt["filter"]) for word in ("decoder", "reward", "value", "target"))


def test_wild_inputs_give_finite_actions_in_range_and_bad_shapes_are_refused():
    ctrl = controller()
    ctrl.reset(np.zeros(7, np.float32))
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs = rng.choice([-3e38, 3e38, 1e20, 0.0], size=17).astype(np.float32)
        committed = rng.choice([-1e30, 1e30, np.nan], size=(2, 8, 4)).astype(np.float32)
        goal = rng.choice([-1e30, 1e30, 0.0], size=7).astype(np.float32)
        a = ctrl.act(obs, committed, goal)
        assert np.isfinite(a).all() and np.abs(a).max() <= 1
    with pytest.raises(ValueError, match="obs_step has shape"):
        ctrl.act(np.zeros(5, np.float32), np.zeros((2, 8, 4), np.float32), np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="committed"):
        ctrl.act(np.zeros(17, np.float32), np.zeros((8, 4), np.float32), np.zeros(7, np.float32))
