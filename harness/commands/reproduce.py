"""`flyhil reproduce`: the paper's Algorithm "Model-based Actor-Critic" end to end, for one row of its table.

Stages, each resumable after an interruption (a finished stage is skipped; collection and training resume
where they stopped):
  1. collect  `--pid-minutes` of PID exploration flight (the paper: about 10 minutes);
  2. train    the model, then the controller, on everything recorded so far;
  3. rounds   collect more flight with the learnt controller and train on, from where the last training
              stopped, until `--total-minutes` (the paper: about 30 minutes, some 25,000 model steps). An
              episode whose controller returns NaN or inf actions lands there and is kept. A round whose
              training diverges (a NaN or inf loss or gradient) ends the rounds: DIR/train_r<N>/diverged.json
              says why, the stages after it are skipped, and the rounds before go on to stages 4 and 5;
  4. select   one round's controller: each round trains a fresh policy and critic, and a later one can fly
              worse. Each flies `--select-pairs` pairs drawn for this (`flyhil pairs --seed --select-seed`:
              neither the scenario file's nor the drawn check pairs of seeds 1 and 2), with its goal trim; the
              one with the most
              successes, then the fewest wall hits, then the lowest final error, is kept (DIR/selection.json);
  5. evaluate that controller (with its goal trim, and its policy alone) and the PID baseline on the
              scenario file, and write their reports.
The selected controller's onboard parts are copied to DIR/models/<config>-yaw-<off|on>.pt, with the round and
the data it was trained on. DIR/stages.json records each stage's wall time.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from harness import NINE_PAIRS
from harness.commands.train import add_preset_options
from learner.onboard.streams import CONFIGS


@dataclass(frozen=True)
class Pipeline:
    """The pipeline's schedule (the paper: about 10 minutes of PID flight, 30 in all): these defaults, then a
    preset's [pipeline] table (learner/configs/presets.toml), then the options given."""

    pid_minutes: float = 10.0
    total_minutes: float = 30.0
    episode_seconds: float = 60.0
    # A learnt controller hovers at its goal: short episodes with goals that change visit more of the cage,
    # the walls included, where the readout needs data (docs/experiments/policy-episodes.md, moving-goals.md).
    policy_episode_seconds: float = 20.0
    policy_goal_seconds: float = 7.0
    rounds: int = 2
    # A later round's model starts trained, and its prediction errors settle within a third of the first
    # round's updates (docs/experiments/cpu-budget.md).
    round_fraction: float = 0.33
    select_pairs: int = 12  # drawn pairs (`flyhil pairs --seed select_seed`), none of the evaluations' pairs
    select_seed: int = 3
    sample_policy: bool = False  # the learnt rounds fly the policy's mean action, not samples of it


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="collect, train, collect more, evaluate: one row of the paper",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--config", choices=sorted(CONFIGS), default="mocapvel")
    p.add_argument("--yaw", choices=("off", "on"), default="off")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--pid-minutes", type=float, default=None)
    p.add_argument("--total-minutes", type=float, default=None)
    p.add_argument("--episode-seconds", type=float, default=None,
                   help="length of one PID exploration episode")  # fmt: skip
    p.add_argument("--policy-episode-seconds", type=float, default=None,
                   help="length of one learnt-controller episode")  # fmt: skip
    p.add_argument("--policy-goal-seconds", type=float, default=None,
                   help="a learnt-controller episode gets a new goal about this often (0: one goal)")  # fmt: skip
    p.add_argument("--rounds", type=int, default=None, help="learnt-controller collection rounds after the first")
    p.add_argument("--iterations", type=int, help="model iterations of the first training (default: the preset's)")
    p.add_argument("--agent-iterations", type=int, help="controller iterations of the first training (the preset's)")
    p.add_argument("--round-fraction", type=float, default=None,
                   help="a later round trains on for this fraction of the first one's model iterations")  # fmt: skip
    add_preset_options(p)
    p.add_argument("--scenarios", default=NINE_PAIRS)
    p.add_argument("--select-pairs", type=int, default=None,
                   help="drawn pairs each round's controller flies (0: the last)")  # fmt: skip
    p.add_argument("--select-seed", type=int, default=None, help="the seed that draws them")
    p.add_argument("--sample-policy", action=argparse.BooleanOptionalAction, default=None,
                   help="the learnt rounds sample u ~ pi (the paper) rather than fly the mean")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.epilog = "Schedule defaults: " + ", ".join(f"{k} {v}" for k, v in asdict(Pipeline()).items())
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harness.pipeline import reproduce  # torch and the flights: only once the options are read

    return reproduce(args)
