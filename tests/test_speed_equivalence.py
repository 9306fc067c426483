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
