"""Model-based actor-critic: gradients through the model reach only the policy, the policy's action range,
the n-step target, the target network, and the alignment check of recorded controls."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from learner.model.agent import AgentConfig, Policy, Value
from learner.model.inputs import ACT_DIM, DataConfig
from learner.model.vld import VLD, VLDConfig
from learner.training.imagination import actor_gradients, agent_losses, discounted, imagine, polyak
from learner.training.synthetic import flights
from learner.training.windows import estimate_action_delay

VLD_CFG = VLDConfig(z_dim=5, s_dim=3, bases=3, hidden=(16,), h_dim=4)
AGENT_CFG = AgentConfig(hidden=(16,), horizon=4, batch=6)
GOAL_DIM = 5


def parts(seed: int = 0, **agent):
    torch.manual_seed(seed)
    cfg = AgentConfig(**{**AGENT_CFG.__dict__, **agent})
    model = VLD(VLD_CFG, obs_dim=3, act_dim=ACT_DIM, goal_dim=GOAL_DIM)
    state = VLD_CFG.z_dim + VLD_CFG.s_dim
    policy, value = Policy(state, GOAL_DIM, cfg), Value(state, GOAL_DIM, cfg)
    start = {
        "z": torch.randn(cfg.batch, VLD_CFG.z_dim),
        "s": torch.randn(cfg.batch, VLD_CFG.s_dim),
        "committed": torch.rand(cfg.batch, 2, 8, 4) * 2 - 1,
        "goal": torch.randn(cfg.batch, GOAL_DIM),
    }
    return model, policy, value, copy.deepcopy(value), start, cfg


def snapshot(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


@pytest.mark.parametrize("delay", [0, 1])
def test_imagined_states_depend_on_the_policy_only_through_the_model(delay):
    model, policy, _, _, start, _ = parts()
    _, z_end, s_end, *_ = imagine(model, policy, start["z"], start["s"], start["committed"], start["goal"], 4, delay)
    grads = torch.autograd.grad((z_end.sum() + s_end.sum()), list(policy.parameters()), allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in grads)


@pytest.mark.parametrize("horizon, delay", [(4, 0), (1, 1)])
def test_the_actor_step_moves_the_policy_and_leaves_model_and_critic_unchanged(horizon, delay):
    """Even a 1-step rollout, whose new action reaches no imagined state, teaches the policy: the value sees
    the committed actions."""
    model, policy, value, target, start, cfg = parts(horizon=horizon)
    before = {name: snapshot(m) for name, m in (("model", model), ("value", value), ("target", target))}
    policy_before = snapshot(policy)
    actor_loss, _, metrics = agent_losses(model, policy, value, target, start, cfg, action_delay=delay)
    actor_gradients(actor_loss, policy)
    torch.optim.Adam(policy.parameters(), 1e-2).step()
    assert all(p.grad is None for m in (model, value, target) for p in m.parameters())
    for name, m in (("model", model), ("value", value), ("target", target)):
        for a, b in zip(before[name], m.parameters(), strict=True):
            assert torch.equal(a, b), name
    assert any(not torch.equal(a, b) for a, b in zip(policy_before, policy.parameters(), strict=True))
    assert torch.isfinite(metrics["imagined_return"])


def test_the_critic_loss_trains_only_the_value_network():
    model, policy, value, target, start, cfg = parts()
    _, critic_loss, _ = agent_losses(model, policy, value, target, start, cfg, action_delay=1)
    critic_loss.backward()
    assert all(p.grad is None for m in (model, policy, target) for p in m.parameters())
    assert any(p.grad.abs().sum() > 0 for p in value.parameters())


def test_discounted_return_is_the_n_step_sum_with_the_bootstrapped_value():
    rewards = torch.tensor([[1.0, 0.0], [2.0, 1.0], [3.0, 0.0]])
    final = torch.tensor([10.0, -1.0])
    g = 0.5
    expected = torch.tensor([1 + g * 2 + g**2 * 3 + g**3 * 10, g * 1 + g**3 * -1])
    torch.testing.assert_close(discounted(rewards, final, g), expected)


def test_the_target_network_follows_at_the_target_rate():
    _, _, value, target, _, _ = parts()
    with torch.no_grad():
        for p in target.parameters():
            p.zero_()
    polyak(target, value, 1e-3)
    for t, v in zip(target.parameters(), value.parameters(), strict=True):
        torch.testing.assert_close(t, 1e-3 * v)


def test_policy_actions_are_squashed_into_the_scaled_range():
    _, policy, *_, start, cfg = parts(action_scale=(1.0, 0.5, 0.0, 1.0))
    with torch.no_grad():
        for p in policy.parameters():
            p.mul_(1e3)  # saturate the tanh
        a = policy(torch.randn(cfg.batch, 8) * 1e3, start["committed"], start["goal"])
    assert a.shape == (cfg.batch, 8, 4)
    assert (a[..., 0].abs() <= 1).all() and (a[..., 1].abs() <= 0.5).all() and (a[..., 2] == 0).all()
    assert (a[..., 0].abs() > 0.99).any()  # saturated, so the bound is what holds it


def test_the_value_is_never_positive_as_a_sum_of_the_papers_rewards_is_not():
    *_, value, _, start, cfg = parts()
    with torch.no_grad():
        for p in value.parameters():
            p.add_(torch.randn_like(p) * 10)  # far from its initialisation, as a drifting critic would be
        v = value(torch.randn(cfg.batch, 8) * 100, start["committed"], start["goal"] * 100)
    assert (v <= 0).all() and torch.isfinite(v).all()


@pytest.mark.parametrize("knots", [1, 2, 8])
def test_policy_sub_actions_hold_each_knot_for_its_share_of_the_interval(knots):
    _, policy, *_, start, cfg = parts(knots=knots)
    a = policy(torch.randn(cfg.batch, 8), start["committed"], start["goal"]).detach()
    held = a.view(cfg.batch, knots, 8 // knots, 4)
    torch.testing.assert_close(held, held[:, :, :1].expand_as(held), rtol=0, atol=0)
    if knots > 1:
        assert (held[:, 1:, 0] != held[:, :-1, 0]).any()  # the knots are free of one another
    with pytest.raises(ValueError, match="knots=3"):
        parts(knots=3)


@pytest.mark.parametrize("shift, detected", [(0, 0), (1, -1), (-1, 1)])
def test_a_control_shifted_by_one_step_is_detected(shift, detected):
    """Synthetic flights obey the recorder's contract (actions[t] moves obs[t+1]); logging the actions one step
    late (shift 1) or early (shift -1) moves the best-fitting delay one step away from 0."""
    eps = flights(3, steps=300, seed=4)
    for ep in eps:
        ep.actions = np.roll(ep.actions, shift, axis=0)
    residuals = estimate_action_delay(eps, DataConfig().streams)
    assert min(residuals, key=residuals.get) == detected
