"""The speed work (issue 26) kept the arithmetic: the model loss's terms, the agent's losses, every gradient norm
and the mean-only filter's outputs on fixed inputs equal, to float tolerance, what the code before it computed
(tests/data/speed_equivalence.json, recorded by tests/speed_cases.py). And the onboard controller's batch-1
filter step gives the same state as the training filter's batched pass."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from speed_cases import CASES, figures

from learner.model.inputs import ACT_DIM, GOAL_DIM
from learner.model.vld import VLD
from learner.training.train import load_config

FIXTURE = json.loads((Path(__file__).parent / "data" / "speed_equivalence.json").read_text())


def flat(d: dict, prefix: str = "") -> dict[str, float]:
    out = {}
    for k, v in d.items():
        out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v}
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_losses_and_gradients_match_the_recorded_figures(name):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        got, want = flat(figures(name)), flat(FIXTURE[name])
    finally:
        torch.set_num_threads(threads)
    assert got.keys() == want.keys()
    bad = {k: (got[k], want[k]) for k in want if not math.isclose(got[k], want[k], rel_tol=2e-4, abs_tol=1e-5)}
    assert not bad, bad


@pytest.mark.parametrize("config", ["mocapvel", "mocap"])
def test_the_batch_one_mean_step_is_the_batched_filter_step(config):
    """Each row of a batched mean-only pass equals the same window filtered alone at batch 1, to float
    tolerance (the onboard controller runs the latter)."""
    cfg = load_config(config, "default")
    torch.manual_seed(1)
    obs_dim = 17 if config == "mocapvel" else 14
    flt = VLD(cfg.vld, obs_dim, ACT_DIM, GOAL_DIM).filter.eval()
    x, u = torch.rand(5, 20, obs_dim) * 2 - 1, torch.rand(5, 20, ACT_DIM) * 2 - 1
    with torch.no_grad():
        batched = flt.run(x, u, mean_only=True)
        for b in range(5):
            one = flt.run(x[b : b + 1], u[b : b + 1], mean_only=True)
            np.testing.assert_allclose(one["z"][0], batched["z"][b], rtol=1e-4, atol=1e-5)
            np.testing.assert_allclose(one["s"][0], batched["s"][b], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(("config", "preset"), [("mocapvel", "default"), ("mocap", "default"), ("mocapvel", "paper")])
@pytest.mark.parametrize("sample", [False, True])
def test_the_onboard_nets_are_the_modules_to_the_bit(config, preset, sample):
    """LearntController's lean batch-1 step (OnboardNets) computes what Filter.filter_step and the readout
    compute, and the policy through vld.sequential what its modules compute, bit for bit."""
    from learner.model.agent import Policy
    from learner.model.vld import relative_goal_dim
    from learner.onboard.controller import OnboardNets

    cfg = load_config(config, preset)
    torch.manual_seed(2)
    obs_dim = 17
    model = VLD(cfg.vld, obs_dim, ACT_DIM, GOAL_DIM)
    goal_dim = GOAL_DIM + relative_goal_dim(cfg.vld)
    policy = Policy(cfg.vld.z_dim + cfg.vld.s_dim, goal_dim, cfg.agent).eval()
    readout = model.reward if cfg.vld.relative_goal else None
    flt = model.filter.eval()
    nets = OnboardNets(flt, readout)
    z, s = torch.randn(1, cfg.vld.z_dim), torch.randn(1, cfg.vld.s_dim)
    with torch.no_grad():
        for _ in range(5):
            x, u = torch.rand(1, obs_dim) * 2 - 1, torch.rand(1, ACT_DIM) * 2 - 1
            step = flt.filter_step(z, s, u, flt.measure(x), mean_only=True)
            z2, s2 = nets.filter_step(z, s, u, x)
            assert torch.equal(step["z"], z2) and torch.equal(step["s"], s2)
            z, s = z2, s2
            if readout is not None:
                assert torch.equal(readout(z), nets.readout(z))
            state, committed, g = torch.cat([z, s], -1), torch.rand(1, 2, 8, 4) * 2 - 1, torch.rand(1, goal_dim)
            gen_a, gen_b = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
            a = policy(state, committed, g, generator=gen_a, deterministic=not sample)
            mean, raw_std = policy.net(torch.cat([state, committed.flatten(1), g], -1)).chunk(2, -1)  # the modules
            if sample:
                std = torch.nn.functional.softplus(raw_std) + policy.cfg.min_std
                mean = mean + std * torch.randn(mean.shape, generator=gen_b)
            assert torch.equal(a, policy.squash(mean))


def test_the_onboard_relative_goal_is_the_batched_one_to_the_bit():
    from learner.model.vld import relative_goal
    from learner.onboard.controller import relative_goal_one

    rng = np.random.default_rng(0)
    for i in range(1500):
        feat = rng.normal(size=(1, 8)) * rng.choice([1e-4, 0.1, 1.0, 10.0], size=(1, 8))
        if i % 7 == 0:
            feat[0, 6:] = 0.0  # no heading: the norm's floor
        feat, goal = (
            torch.from_numpy(feat.astype(np.float32)),
            torch.from_numpy(rng.normal(size=(1, 5)).astype(np.float32)),
        )
        for yaw in (False, True):
            for scale in (2.0, 1.7):
                assert torch.equal(relative_goal(feat, goal, scale, yaw), relative_goal_one(feat, goal, scale, yaw))
