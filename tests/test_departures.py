"""The departures table (docs/learner.md) lists every way the default preset differs from the paper's, and
nothing else: both presets resolved for every configuration, their differing keys against the table's."""

import argparse
from dataclasses import asdict
from pathlib import Path

import pytest

from harness.pipeline import schedule
from harness.results import departure_rows
from learner.onboard.streams import CONFIGS
from learner.training.presets import presets
from learner.training.train import load_config, resolve

DOC = Path(__file__).resolve().parents[1] / "docs" / "learner.md"


def flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def differing(config: str, a: str, b: str) -> set[str]:
    x, y = flat(resolve(config, a)), flat(resolve(config, b))
    keys = {k for k in x if x[k] != y[k]}
    pa, pb = (asdict(schedule(argparse.Namespace(config=config, preset=p))) for p in (a, b))
    return keys | {f"pipeline.{k}" for k in pa if pa[k] != pb[k]}


def table_keys() -> set[str]:
    return {key for _, keys in departure_rows(DOC.read_text()) for key in keys}


def test_every_difference_between_the_default_and_the_paper_preset_has_a_row_and_every_row_a_difference():
    found = set().union(*(differing(c, "default", "paper") for c in CONFIGS))
    listed = table_keys()
    assert found - listed == set(), f"departures without a row in {DOC.name}: {sorted(found - listed)}"
    assert listed - found == set(), f"rows whose keys no longer differ: {sorted(listed - found)}"


def test_a_new_departure_without_a_row_fails(monkeypatch):
    tables = presets()
    tables["presets"]["default"] = tables["presets"]["default"] | {"grad_clip": 5.0}
    monkeypatch.setattr("learner.training.presets.presets", lambda: tables)
    found = set().union(*(differing(c, "default", "paper") for c in CONFIGS))
    assert "grad_clip" in found - table_keys()


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_the_paper_preset_is_the_papers_hyper_parameters(config):
    cfg = load_config(config, "paper")
    assert (cfg.vld.z_dim, cfg.vld.s_dim, cfg.vld.bases) == (32, 32, 32)
    assert (cfg.model_lr, cfg.model_batch, cfg.agent.policy_lr, cfg.agent.value_lr) == (3e-4, 64, 1e-4, 3e-4)
    assert (cfg.agent.batch, cfg.agent.gamma, cfg.agent.target_rate) == (128, 0.95, 1e-3)
    assert 3 <= cfg.agent.horizon <= 10 and 40 <= cfg.data.window <= 80
    assert cfg.agent.knots == 8 and cfg.agent.prior_weight == 0 and cfg.agent.near_goal_fraction == 0
    assert cfg.vld.reward_head == "mlp" and not cfg.vld.relative_goal and not cfg.vld.residual
    assert cfg.loss.nll_beta == 0 and cfg.loss.base_l1 == 0 and cfg.kl_warmup <= 1
    assert cfg.agent_iterations == 0 and cfg.reward_iterations == 0 and cfg.warm_agent  # Algorithm 1
    velocity_observed = config in ("mocapvel", "lidarvel")
    assert cfg.vld.init_encoder == ("mlp" if velocity_observed else "rnn")
    assert "lidar_rate" not in cfg.data.streams and "lidar_velocity" not in cfg.data.streams
    assert schedule(argparse.Namespace(config=config, preset="paper")).sample_policy
