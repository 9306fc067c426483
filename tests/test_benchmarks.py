"""The benchmarks are scripts nobody runs in the suite otherwise: the learner's broke unnoticed when the
policy began to see the relative goal. Each one-repeat run must print its figures, each a positive number."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_learner_benchmark_prints_each_figure_beside_its_baseline():
    run = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_learner.py"), "--repeats", "1"],
        capture_output=True, text=True, cwd=ROOT, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    figures = dict(re.findall(r"(\w+) ([0-9.]+)", run.stdout))
    for name in ("onboard_step_ms", "baseline_one_mlp_ms", "tof_fix_ms", "baseline_onboard_step_ms",
                 "model_iters_per_s", "baseline_gru_iters_per_s", "controller_iters_per_s",
                 "baseline_horizon1_iters_per_s"):  # fmt: skip
        assert float(figures[name]) > 0, run.stdout
