"""`flyhil train`: fit the latent dynamics model and the actor-critic to recorded flights (learner.training.train)."""

from __future__ import annotations

import argparse
import sys

from learner.training.train import PRESETS, TrainingDiverged, load_config, train


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the learnt model and controller", description=__doc__)
    p.add_argument("--data", required=True, help="folder of recorded episodes (index.json + .npz)")
    p.add_argument("--config", default="mocapvel", help=f"a preset {sorted(PRESETS)} or a TOML file")
    p.add_argument("--out", required=True, help="run folder: checkpoints, log and figures; resumed if present")
    p.add_argument("--iterations", type=int, help="override the config's model iteration count")
    p.add_argument("--agent-iterations", type=int, help="override the config's controller iteration count")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--device", help="cpu (default) or cuda")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    given = {"iterations": args.iterations, "agent_iterations": args.agent_iterations, "seed": args.seed,
             "device": args.device}  # fmt: skip
    overrides = {k: v for k, v in given.items() if v is not None}
    cfg = load_config(args.config, overrides)
    try:
        metrics = train(cfg, args.data, args.out)
    except TrainingDiverged as e:
        print(f"flyhil train: {e}", file=sys.stderr)
        return 3
    for name, value in metrics.items():
        print(f"{name:18s} {value:.5g}")
    return 0
