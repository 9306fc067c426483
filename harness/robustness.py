"""The robustness report: a controller flown through fault scenarios (scenarios/faults/), one table row per
fault case (fault and swept severity or duration) beside the fault-free row, with the flights that hit a wall,
were disarmed (Betaflight's failsafe) or ended in an error counted and flagged.

The flights are the scenario runner's (harness/evaluate.py): every fault file flies the same pairs with the
same seeds as the fault-free row, so each row differs from it only by its faults.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from harness.evaluate import FlightResult, Job, plan
from harness.report import _mean_std, write_csv
from harness.scenarios import load_scenario


def fault_jobs(files: list[Path], settings: list[str], configs: list[str], controller: str, repeat: int,
               seed: int, record_dir: str | None, time_limit_s: float | None = None) -> list[Job]:  # fmt: skip
    """The fault-free flights (from the first file's base) and then every fault case of every file."""
    jobs = []
    for i, path in enumerate(files):
        sc = load_scenario(path)
        if time_limit_s is not None:
            sc = replace(sc, rules=replace(sc.rules, time_limit_s=time_limit_s))
        if i == 0:
            jobs += plan(sc, settings, configs, controller, repeat, seed, record_dir, fault_cases=[-1])
        jobs += plan(sc, settings, configs, controller, repeat, seed, record_dir)
    return jobs


def robustness_table(results: list[FlightResult]) -> str:
    # Keyed by the level as printed: a fault-free flight's level is NaN, and NaNs that came back from different
    # worker processes are different objects, each unequal to the others, so they would each get a row.
    rows: dict[tuple[str, str, str], list[FlightResult]] = {}
    for r in results:
        rows.setdefault((r.config, r.fault, "–" if math.isnan(r.level) else f"{r.level:g}"), []).append(r)
    lines = [
        "| Config | Fault | Level | Flights | Success | Final error (cm) | Hit wall | Disarmed | Errors |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (config, fault, level), rs in rows.items():
        ok = [r for r in rs if r.success]
        walls, disarms, errs = (sum(getattr(r, k) != v for r in rs) for k, v in
                                (("hit_wall", False), ("disarmed", False), ("error", "")))  # fmt: skip
        flag = lambda n: f"**{n}** ⚠" if n else "0"  # noqa: E731 - a one-line formatter
        lines.append(
            f"| {config} | {fault or 'none (fault-free)'} | {level} | {len(rs)} "
            f"| {100 * len(ok) / len(rs):.0f}% | {_mean_std([r.final_position_error_cm for r in ok])} "
            f"| {flag(walls)} | {flag(disarms)} | {flag(errs)} |"
        )
    return "\n".join(lines)


def flagged(results: list[FlightResult]) -> str:
    lines = []
    for r in results:
        why = [w for w, bad in (("hit a wall", r.hit_wall), ("disarmed", r.disarmed), (r.error, bool(r.error))) if bad]
        if why:
            lines.append(f"- {r.fault or 'fault-free'} {'' if np.isnan(r.level) else r.level:} {r.setting} "
                         f"pair {r.pair} r{r.repeat}: {'; '.join(why)}")  # fmt: skip
    return "\n".join(lines) or "none"


def write_robustness(out: Path, results: list[FlightResult], controller: str, command: str, wall_s: float) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(results, out / "results.csv")
    text = (f"# Robustness: {controller}\n\n`{command}` ({len(results)} flights, {wall_s:.0f} s)\n\n"
            "Success and final position error (mean ± std over the successful flights) per fault case; flights "
            "that hit a wall, were disarmed or ended in an error are counted (⚠) and listed below.\n\n"
            f"{robustness_table(results)}\n\n## Flagged flights\n\n{flagged(results)}\n")  # fmt: skip
    path = out / "robustness.md"
    path.write_text(text)
    return path
