"""`flyhil train`: fit the latent dynamics model and the actor-critic to recorded flights (learner.training.train)."""

from __future__ import annotations

import argparse
import sys

from learner.onboard.streams import CONFIGS
from learner.training.presets import parse_set, presets


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the learnt model and controller", description=__doc__)
    p.add_argument("--data", required=True, help="folder of recorded episodes (index.json + .npz)")
    p.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel", help="drone configuration")
    add_preset_options(p)
    p.add_argument("--out", required=True, help="run folder: checkpoints, log and figures; resumed if present")
    p.add_argument("--iterations", type=int, help="override the config's model iteration count")
    p.add_argument("--agent-iterations", type=int, help="override the config's controller iteration count")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--device", help="cpu (default) or cuda")
    p.set_defaults(func=run)


def add_preset_options(p: argparse.ArgumentParser) -> None:
    """The training-config options `train` and `reproduce` share (learner/configs/presets.toml)."""
    p.add_argument("--preset", default="default",
                   help=f"training presets, comma separated, applied left to right: {sorted(presets()['presets'])} "
                        "or TOML files")  # fmt: skip
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                   help="override config keys after the presets, e.g. agent.horizon=10")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from harness.commands.evaluate import check_out_dir
    from learner.training.train import TrainingDiverged, load_config, train

    for option, value, least in (
        ("--iterations", args.iterations, 1),
        ("--agent-iterations", args.agent_iterations, 0),
    ):
        if value is not None and value < least:
            raise ValueError(f"{option} {value} must be at least {least}")
    if not Path(args.data).is_dir():
        raise ValueError(f"--data {args.data!r}: no such folder")
    given = {"iterations": args.iterations, "agent_iterations": args.agent_iterations, "seed": args.seed,
             "device": args.device}  # fmt: skip
    overrides = parse_set(args.set) | {k: v for k, v in given.items() if v is not None}
    cfg = load_config(args.config, args.preset, overrides)
    check_out_dir(Path(args.out))
    try:
        metrics = train(cfg, args.data, args.out)
    except TrainingDiverged as e:
        print(f"flyhil train: {e}", file=sys.stderr)
        return 3
    for name, value in metrics.items():
        print(f"{name:18s} {value:.5g}")
    return 0
