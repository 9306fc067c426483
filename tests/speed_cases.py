"""Fixed inputs and the figures they give: the model loss's terms, the agent's losses and every gradient norm,
and the mean-only filter's outputs, for a few presets and sizes. tests/data/speed_equivalence.json holds them as
the code before the speed work (issue 26) computed them; tests/test_speed_equivalence.py checks today's against it.

    .venv/bin/python tests/speed_cases.py > tests/data/speed_equivalence.json   # only to re-record
"""

from __future__ import annotations

import copy
import json
import sys

import numpy as np
import torch

from learner.model.agent import Policy, Value
from learner.model.inputs import ACT_DIM, GOAL_DIM
from learner.model.vld import VLD, relative_goal_dim
from learner.training.imagination import agent_losses
from learner.training.losses import model_loss
from learner.training.synthetic import flights
from learner.training.train import imagination_starts, load_config
from learner.training.windows import Windows

# name: (configuration, preset, model batch, agent batch)
CASES = {
    "tiny": ("mocapvel", "tiny", 8, 16),
    "default": ("mocapvel", "default", 8, 16),
    "default_mocap_rnn": ("mocap", "default", 6, 12),
    "paper": ("mocapvel", "paper", 6, 12),
}


def norms(named) -> dict[str, float]:
    return {n: float(p.grad.norm()) if p.grad is not None else 0.0 for n, p in named}


def figures(name: str) -> dict:
    config, preset, model_batch, agent_batch = CASES[name]
    cfg = load_config(config, preset)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    windows = Windows(flights(3, steps=120), cfg.data)
    obs_dim = windows.x[0].shape[1]
    model = VLD(cfg.vld, obs_dim, ACT_DIM, GOAL_DIM)
    state_dim, goal_dim = cfg.vld.z_dim + cfg.vld.s_dim, GOAL_DIM + relative_goal_dim(cfg.vld)
    policy, value = Policy(state_dim, goal_dim, cfg.agent), Value(state_dim, goal_dim, cfg.agent)
    target = copy.deepcopy(value).requires_grad_(False)
    batch = {k: torch.from_numpy(v) for k, v in windows.sample(model_batch, rng).items()}
    out = {}

    loss, metrics = model_loss(model, batch, cfg.loss, 0.7)
    loss.backward()
    out["model_loss"] = float(loss.detach())
    out["model_metrics"] = {k: float(v) for k, v in metrics.items()}
    out["model_grad_norms"] = norms(model.named_parameters())
    model.zero_grad()

    start = imagination_starts(model, batch, agent_batch, rng)
    actor, critic, agent_metrics = agent_losses(model, policy, value, target, start, cfg.agent, cfg.data.action_delay)
    out["actor_loss"], out["critic_loss"] = float(actor.detach()), float(critic.detach())
    out["agent_metrics"] = {k: float(v) for k, v in agent_metrics.items()}
    (actor + critic).backward()
    out["agent_grad_norms"] = norms([*(("policy." + n, p) for n, p in policy.named_parameters()),
                                     *(("value." + n, p) for n, p in value.named_parameters())])  # fmt: skip
    out["agent_model_grad_norm"] = float(torch.sqrt(sum((p.grad**2).sum() for p in model.parameters()
                                                        if p.grad is not None)))  # fmt: skip

    with torch.no_grad():
        run = model.filter.run(batch["x"], batch["u"], mean_only=True)
    out["filter_mean_only"] = {
        "z_sum": float(run["z"].double().sum()), "z_abs": float(run["z"].double().abs().sum()),
        "s_sum": float(run["s"].double().sum()),
        "z_prior_var": float(run["z_prior"][1].double().sum()), "s_post_var": float(run["s_post"][1].double().sum()),
    }  # fmt: skip
    return out


def all_figures() -> dict:
    torch.set_num_threads(1)
    return {name: figures(name) for name in CASES}


if __name__ == "__main__":
    json.dump(all_figures(), sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")
