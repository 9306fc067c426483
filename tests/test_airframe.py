"""The airframe files: the XML's mass properties come from the TOML's component breakdown, overrides work,
and bad files or values get errors that name them."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from harness.airframe import Component, Overrides, load_airframe, mass_properties
from harness.paths import data_dir
from harness.sim import LB, SLUG_FT2, AirframeError, Sim, SimConfig, Start, trim_hover_command

# The paper: 640 g without the battery, 181 g battery.
PAPER_FRAME_KG, PAPER_BATTERY_KG = 0.640, 0.181


@pytest.fixture(scope="module")
def sim() -> Sim:
    return Sim()


def test_masses_are_the_papers():
    cfg = load_airframe()
    battery = [c for c in cfg.components if c.name == cfg.battery_component]
    frame = [c for c in cfg.components if c.name != cfg.battery_component]
    assert sum(c.mass_kg for c in frame) == pytest.approx(PAPER_FRAME_KG, abs=1e-9)
    assert battery[0].mass_kg == pytest.approx(PAPER_BATTERY_KG, abs=1e-9)


def test_jsbsim_mass_properties_match_the_component_breakdown(sim):
    total = mass_properties(load_airframe().components)
    fdm = sim.fdm
    assert fdm["inertia/weight-lbs"] * LB == pytest.approx(total.mass_kg, rel=1e-4)
    assert fdm["inertia/cg-z-in"] * 0.0254 == pytest.approx(total.cg_m[2], abs=1e-5)
    for i, axis in enumerate("xyz"):
        assert fdm[f"inertia/i{axis}{axis}-slugs_ft2"] * SLUG_FT2 == pytest.approx(total.inertia_kgm2[i, i], rel=1e-3)
    # Below the m/12 l^2 upper bound for this size class (jsbsim-quadrotor.md).
    assert np.all(np.diag(total.inertia_kgm2) < 2.4e-3)


def test_parallel_axis_theorem_for_a_symmetric_pair():
    pair = [Component("a", 1.0, "point", (0.1, 0.0, 0.0)), Component("b", 1.0, "point", (-0.1, 0.0, 0.0))]
    mp = mass_properties(pair)
    assert mp.cg_m == pytest.approx([0, 0, 0])
    assert np.diag(mp.inertia_kgm2) == pytest.approx([0.0, 0.02, 0.02])


@pytest.mark.parametrize(
    "field, value",
    [("mass_kg", 0.1), ("mass_kg", float("nan")), ("soc", 1.5), ("soc", -0.1), ("thrust_scale", 0.0),
     ("motor_tau_s", 0.0), ("inertia_kgm2", (1e-3, 1e-3, 5e-3)), ("payload_offset_m", (0.5, 0, 0))],
)  # fmt: skip
def test_overrides_out_of_physical_range_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        Overrides(**{field: value})


def test_mass_override_raises_the_hover_command_and_reset_restores_it(sim):
    nominal = trim_hover_command(sim)
    heavy = trim_hover_command(sim, Overrides(mass_kg=1.0))
    assert heavy > nominal + 0.02
    sim.reset(Start())
    assert sim.fdm["inertia/weight-lbs"] * LB == pytest.approx(PAPER_FRAME_KG + PAPER_BATTERY_KG, rel=1e-4)
    assert trim_hover_command(sim) == nominal


def test_thrust_scale_and_soc_overrides(sim):
    s = sim.reset(Start(), Overrides(soc=0.2))
    assert s.soc == pytest.approx(0.2)
    assert s.battery_voltage_v < 15.2  # 4S at 20 % charge: about 3.7 V per cell
    assert trim_hover_command(sim, Overrides(thrust_scale=0.8)) > trim_hover_command(sim)


def test_inertia_override_reloads_and_takes_effect():
    sim = Sim()
    nominal = sim.nominal_inertia_kgm2
    want = tuple(2 * i for i in nominal)
    sim.reset(Start(), Overrides(inertia_kgm2=want))
    got = tuple(sim.fdm[f"inertia/i{a}{a}-slugs_ft2"] * SLUG_FT2 for a in "xyz")
    assert got == pytest.approx(want, rel=1e-4)  # JSBSim converts units with its own constants
    sim.reset(Start())
    assert tuple(sim.fdm[f"inertia/i{a}{a}-slugs_ft2"] * SLUG_FT2 for a in "xyz") == pytest.approx(nominal)


def test_payload_offset_shifts_the_centre_of_mass(sim):
    sim.reset(Start(), Overrides(mass_kg=0.921, payload_offset_m=(0.05, 0.0, 0.0)))
    # 100 g, 5 cm forward: the CG moves 100/921 * 5 cm forward (structural X points aft).
    shift_m = -(sim.fdm["inertia/cg-x-in"] - 0.0) * 0.0254
    assert shift_m == pytest.approx(0.1 / 0.921 * 0.05, rel=1e-3)


def broken_airframe(tmp_path: Path, xml_text: str) -> Path:
    shutil.copy(data_dir("airframes") / "flyhil_quad.toml", tmp_path / "broken.toml")
    (tmp_path / "flyhil_quad").mkdir()
    (tmp_path / "flyhil_quad" / "flyhil_quad.xml").write_text(xml_text)
    return tmp_path / "broken.toml"


def test_an_airframe_file_that_does_not_load_names_itself(tmp_path):
    path = broken_airframe(tmp_path, "<fdm_config name='x'><metrics>not closed")
    with pytest.raises(AirframeError, match=r"flyhil_quad\.xml"):
        Sim(SimConfig(airframe=str(path)))


def test_a_missing_airframe_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such_frame"):
        load_airframe("no_such_frame")


def test_a_component_with_a_bad_shape_is_named():
    with pytest.raises(ValueError, match="'cube'"):
        Component("x", 0.1, "cube", (0, 0, 0))


def test_start_outside_the_cage_is_rejected(sim):
    with pytest.raises(ValueError, match="outside the cage"):
        sim.reset(Start(position_m=(1.6, 0.0, 1.0)))


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), 0.5])
def test_bad_dt_is_rejected(dt):
    with pytest.raises(ValueError, match="dt_s"):
        SimConfig(dt_s=dt)
