"""The harness reads a device file, as the drone does: its ToF ranging reaches the emulated parts, and a bad
file is refused, with one line naming the key, before any flight."""

import dataclasses

import numpy as np
import pytest

from harness.cli import main
from harness.flight import fly
from harness.sim import Start
from learner.onboard.devices import DeviceConfig, TofEndpoint, load_device_config
from learner.onboard.loop import LoopConfig

GOAL = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def test_the_device_files_ranging_is_what_the_emulated_parts_are_set_to():
    devices = DeviceConfig(tof=TofEndpoint(distance_mode="short", timing_budget_ms=33))
    worlds = []
    flight = fly("pid", LoopConfig(config="lidarvel"), Start(position_m=(0.0, 0.0, None)), GOAL, 1.0, seed=1,
                 land=False, on_world=worlds.append, devices=devices)  # fmt: skip
    assert (flight.loop.tof.distance_mode, flight.loop.tof.timing_budget_ms) == ("short", 33)
    setups = [s._ranging_setup for s in worlds[0].ring.sensors]
    assert {s.mode for s in setups} == {"short"}
    assert all(abs(s.budget_s - 0.033) < 0.002 for s in setups)  # the ULD's words decode to the budget asked for


def test_the_default_ranging_is_long_mode_with_a_reading_every_step():
    tof = DeviceConfig().tof
    assert (tof.distance_mode, tof.period_ms) == ("long", 72)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ('[tof]\ndistance_mode = "medium"\n', r"tof\.distance_mode='medium'"),
        ("[tof]\ntiming_budget_ms = 15\n", r"tof\.timing_budget_ms=15 in long mode"),
        ("[tof]\nperiod_ms = 40\n", r"tof\.period_ms=40"),
        ("[tof]\nrange_mode = 1\n", "unknown key"),
    ],
)
def test_a_bad_device_file_is_one_line_before_any_flight(tmp_path, capsys, table, message):
    path = tmp_path / "devices.toml"
    path.write_text(table)
    with pytest.raises(ValueError, match=message):
        load_device_config(path)
    out = tmp_path / "report"
    code = main(["evaluate", "--controller", "pid", "--config", "lidarvel", "--devices", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("flyhil evaluate: error:")
    assert not out.exists()  # nothing flown, nothing written


def test_the_real_drones_device_file_loads_and_differs_from_the_emulated_default():
    real = load_device_config()
    assert real.fc.endpoint == "/dev/ttyAMA0" and real.tof.bus == "/dev/i2c-1"
    assert dataclasses.replace(real.tof, bus="emulated", xshut_pins=()) == DeviceConfig().tof
