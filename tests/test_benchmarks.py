"""The benchmarks are scripts nobody runs in the suite otherwise: the learner's broke unnoticed when the
policy began to see the relative goal. Each one-repeat run must print its figures, each a positive number."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_learner_benchmark_prints_each_figure_beside_its_baseline():
    run = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_learner.py"), "--repeats", "1"],
        capture_output=True, text=True, cwd=ROOT, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    figures = dict(re.findall(r"(\w+) ([0-9.]+)", run.stdout))
    for name in ("onboard_step_ms", "baseline_one_mlp_ms", "tof_fix_ms", "baseline_onboard_step_ms",
                 "model_iters_per_s", "baseline_autograd_scan_iters_per_s", "baseline_gru_iters_per_s",
                 "controller_iters_per_s",
                 "baseline_horizon1_iters_per_s"):  # fmt: skip
        assert float(figures[name]) > 0, run.stdout


def _figures(args: list[str]) -> tuple[str, dict[str, str]]:
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_loop.py"), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    return run.stdout, dict(re.findall(r"(\w+) ([0-9.]+)", run.stdout))


def test_the_loop_benchmark_prints_each_loop_beside_the_fc():
    out, figures = _figures(["--seconds", "0.5", "--repeats", "1", "--no-collect"])
    for name in ("fc_realtime_factor", "loop_realtime_factor", "loop_lidar_realtime_factor",
                 "baseline_fc_realtime_factor", "over_fc"):  # fmt: skip
        assert float(figures[name]) > 0, out


@pytest.mark.slow
def test_the_loop_benchmark_flies_a_baseline_checkout_beside_this_one():
    out, figures = _figures(["--baseline", str(ROOT), "--seconds", "0.5", "--repeats", "1"])
    assert float(figures["loop_realtime_factor"]) > 0 and float(figures["baseline"]) > 0, out
