"""The controller checkpoint: the onboard parts of a trained model (filter, policy, readout) and their configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from learner.config import from_dict
from learner.model.agent import AgentConfig, Policy
from learner.model.inputs import ACT_DIM, GOAL_DIM, DataConfig
from learner.model.vld import TRUTH_FEATURES, Filter, VLDConfig, mlp, relative_goal_dim
from learner.paths import atomic_write

CHECKPOINT_KIND = "flyhil-controller-v1"


def atomic_torch_save(obj: Any, path: Path) -> None:
    """torch.save through learner.paths.atomic_write: a crash never leaves half a checkpoint."""
    atomic_write(Path(path), lambda fh: torch.save(obj, fh))


def save_controller(
    path: str | Path,
    filt: Filter,
    policy: Policy,
    data: DataConfig,
    obs_slices: dict[str, tuple[int, int]],
    step: int,
    readout: torch.nn.Module | None = None,
) -> None:
    atomic_torch_save(
        {
            "kind": CHECKPOINT_KIND,
            "step": step,
            "vld": dataclasses.asdict(filt.cfg),
            "agent": dataclasses.asdict(policy.cfg),
            "data": dataclasses.asdict(data),
            "obs_dim": filt.obs_dim,
            "obs_slices": {k: list(v) for k, v in obs_slices.items()},
            "filter": filt.state_dict(),
            "policy": policy.state_dict(),
        }
        | ({"readout": readout.state_dict()} if readout is not None else {}),
        Path(path),
    )


@dataclasses.dataclass
class ControllerParts:
    """What a controller checkpoint holds, built: the networks in eval mode and the configs they need."""

    filter: Filter
    policy: Policy
    readout: torch.nn.Module | None  # the truth readout, for a model with vld.relative_goal
    data: DataConfig
    obs_slices: dict[str, tuple[int, int]]
    provenance: dict[str, Any]  # how it was made, where `flyhil reproduce` published it; else {}


def load_parts(path: str | Path) -> ControllerParts:
    """The networks of a checkpoint written by `save_controller`, on the CPU."""
    ckpt = torch.load(Path(path), map_location="cpu", weights_only=True)
    if ckpt.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"{path}: not a controller checkpoint (kind {ckpt.get('kind')!r}, need {CHECKPOINT_KIND})")
    vld_cfg = from_dict(VLDConfig, ckpt["vld"])
    agent_cfg = from_dict(AgentConfig, ckpt["agent"])
    filt = Filter(vld_cfg, ckpt["obs_dim"], ACT_DIM)
    filt.load_state_dict(ckpt["filter"])
    readout = None
    if vld_cfg.relative_goal:
        readout = mlp(vld_cfg.z_dim, TRUTH_FEATURES, vld_cfg.hidden)
        readout.load_state_dict(ckpt["readout"])
    policy = Policy(vld_cfg.z_dim + vld_cfg.s_dim, GOAL_DIM + relative_goal_dim(vld_cfg), agent_cfg)
    policy.load_state_dict(ckpt["policy"])
    return ControllerParts(filt.eval(), policy.eval(), readout.eval() if readout is not None else None,
                           from_dict(DataConfig, ckpt["data"]), {k: tuple(v) for k, v in ckpt["obs_slices"].items()},
                           ckpt.get("provenance", {}))  # fmt: skip
