"""The committed controllers under models/: onboard parts only, small, named after their row, and carrying
the command and data budget that made them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from learner.controller import load_controller
from learner.streams import config_streams

MODELS = sorted((Path(__file__).resolve().parents[1] / "models").glob("*.pt"))


def test_there_is_a_committed_mocapvel_controller():
    assert "mocapvel-yaw-off.pt" in {m.name for m in MODELS}


@pytest.mark.parametrize("path", MODELS, ids=[m.stem for m in MODELS])
def test_a_committed_controller_loads_and_says_what_it_was_trained_on(path):
    assert path.stat().st_size < 5_000_000
    config, _, yaw = path.stem.partition("-yaw-")
    ckpt = torch.load(path, weights_only=True)
    assert set(ckpt) >= {"filter", "policy", "provenance"} and not {"decoder", "value", "model"} & set(ckpt)
    prov = ckpt["provenance"]
    assert f"--config {config}" in prov["command"] and f"--yaw {yaw}" in prov["command"]
    assert 0 < prov["flight_minutes"] <= 31  # the paper's budget: about 30 minutes of flight
    # Trained on what this configuration's preprocessing makes of its streams (LiDAR adds rates, a velocity).
    assert set(ckpt["data"]["streams"]) <= set(ckpt["obs_slices"])
    assert {name.removesuffix("_rate").removesuffix("_velocity") for name in ckpt["obs_slices"]} <= {
        name.removesuffix("_velocity") for name in config_streams(config)
    }
    ctrl = load_controller(path)
    width = max(stop for _, stop in ckpt["obs_slices"].values())
    ctrl.reset(np.array([0, 0, 1, 1, 0, 0, 0], np.float32))
    for _ in range(ctrl.filter.cfg.init_window + 2):
        a = ctrl.act(np.zeros(width, np.float32), np.zeros((2, 8, 4), np.float32), np.array([0, 0, 1, 1, 0, 0, 0]))
    assert a.shape == (8, 4) and np.all(np.abs(a) <= 1)
