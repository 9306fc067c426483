"""Fault scenario files: bad specs named by file, line and field; sweeps; domain randomisation draws."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import pytest

from harness.commands.robustness import add_parser, fault_files
from harness.evaluate import FlightResult
from harness.randomisation import RandomisationConfig, draw
from harness.robustness import robustness_table
from harness.scenarios import ScenarioError, load_scenario
from learner.config import from_toml

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "f.toml"
    path.write_text(f'base = "{ROOT / "scenarios" / "fly_to_marker.toml"}"\n' + body)
    return path


@pytest.mark.parametrize(
    ("body", "line", "field"),
    [
        ('\n[[faults]]\nkind = "gremlins"\n', 4, "kind"),
        ('\n[[faults]]\nkind = "mocap_dropout"\nseverity = 0.5\nduration_s = -2.0\n', 6, "duration_s"),
        ('\n[[faults]]\nkind = "mocap_dropout"\nseverity = [0.5, 1.5]\n', 5, "severity"),
        ('\n[[faults]]\nkind = "mocap_freeze"\n\n[[faults]]\nkind = "motor_loss"\nseverity = 2.0\nmotor = 1\n', 8,
         "severity"),
    ],
)  # fmt: skip
def test_a_bad_fault_spec_names_the_file_line_and_field(tmp_path, body, line, field):
    path = write(tmp_path, body)
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert str(e.value).startswith(f"{path}:{line}:") and field in str(e.value)


def test_every_fault_file_loads_and_sweeps_inherit_the_base_pairs():
    base = load_scenario(ROOT / "scenarios" / "fly_to_marker.toml")
    for path in sorted((ROOT / "scenarios" / "faults").glob("*.toml")):
        sc = load_scenario(path)
        assert sc.fault_cases and sc.settings == base.settings and sc.rules == base.rules, path
    freeze = load_scenario(ROOT / "scenarios" / "faults" / "mocap_freeze.toml")
    assert [c.level for c in freeze.fault_cases] == [0.3, 1.0]
    assert [c.faults[0].duration_s for c in freeze.fault_cases] == [0.3, 1.0]


def test_the_robustness_table_counts_and_flags_walls_and_disarms():
    free = FlightResult("yaw_off", "mocapvel", "pid", 0, 0, 1, success=True, final_position_error_cm=5.0)
    hit = FlightResult("yaw_off", "mocapvel", "pid", 0, 0, 1, fault="serial_silent", level=1.0, hit_wall=True,
                       disarmed=True)  # fmt: skip
    table = robustness_table([free, hit])
    assert "| none (fault-free) | – | 1 | 100% | 5.00 ± 0.00 |" in table
    # Fault-free flights flown by other worker processes each bring their own NaN level: still one row.
    more = [dataclasses.replace(free, pair=k, level=float("nan")) for k in range(1, 3)]
    assert "| none (fault-free) | – | 3 | 100% | 5.00 ± 0.00 |" in robustness_table([free, *more, hit])
    assert "| serial_silent | 1 | 1 | 0% | – | **1** ⚠ | **1** ⚠ | 0 |" in table


def test_randomised_draws_stay_in_their_ranges_and_repeat_from_the_seed(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text("[randomisation]\nmass_kg = [0.7, 1.0]\ninertia_scale = [0.8, 1.25]\nthrust_scale = [0.9, 1.1]\n"
                    "motor_tau_s = [0.02, 0.04]\nsoc = [0.5, 1.0]\n")  # fmt: skip
    cfg = from_toml(RandomisationConfig, path, "randomisation")
    nominal = (0.004, 0.004, 0.007)
    draws = [draw(cfg, seed, nominal) for seed in range(200)]
    for ov in draws:
        assert 0.7 <= ov.mass_kg <= 1.0 and 0.9 <= ov.thrust_scale <= 1.1 and 0.02 <= ov.motor_tau_s <= 0.04
        assert 0.5 <= ov.soc <= 1.0
        assert all(0.8 * n - 1e-12 <= i <= 1.25 * n + 1e-12 for i, n in zip(ov.inertia_kgm2, nominal, strict=True))
    assert draws[17] == draw(cfg, 17, nominal) and draws[17] != draws[18]
    assert max(d.mass_kg for d in draws) > 0.95 and min(d.mass_kg for d in draws) < 0.75  # the whole range
    assert draw(RandomisationConfig(), 3, nominal).mass_kg is None
    with pytest.raises(ValueError, match="mass_kg"):
        RandomisationConfig(mass_kg=(1.0, 0.5))
    assert math.isfinite(draws[0].mass_kg)


def test_randomised_collection_records_each_episodes_airframe(tmp_path):
    from harness.collection import collect
    from harness.randomisation import load_randomisation
    from learner.onboard.episode import load_folder

    cfg = load_randomisation("airframes/randomisation.toml")
    collect(tmp_path, "mocapvel", 0.2, episode_seconds=6.0, randomisation=cfg)
    episodes = load_folder(tmp_path)
    drawn = [ep.meta["overrides"] for ep in episodes]
    assert len(drawn) == 2 and drawn[0] != drawn[1]
    for d in drawn:
        assert cfg.mass_kg[0] <= d["mass_kg"] <= cfg.mass_kg[1]
        assert cfg.soc[0] <= d["soc"] <= cfg.soc[1]


def test_robustness_flies_every_fault_file_named_whether_comma_separated_or_repeated():
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["robustness", "--out", "x", "--faults", "a.toml", "--faults", "b.toml, c.toml"])
    assert fault_files(args.faults) == [Path("a.toml"), Path("b.toml"), Path("c.toml")]
    everything = fault_files(parser.parse_args(["robustness", "--out", "x"]).faults)
    assert everything == sorted((ROOT / "scenarios" / "faults").glob("*.toml")) and len(everything) > 5
    with pytest.raises(ValueError, match="--faults ' , ': names nothing"):
        fault_files([" , "])
