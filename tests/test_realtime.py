"""Real time with the onboard program in its own process (harness/realtime.py): a LiDAR configuration flown
through the I2C server by `flyhil fly --realtime` and `flyhil evaluate --realtime`, and the pieces around it."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import pytest

from harness.realtime import room_trim_for, toml_table
from harness.world import WorldConfig
from learner.config import from_toml
from learner.onboard.loop import LoopConfig
from learner.onboard.slot import TrimConfig

ROOT = Path(__file__).resolve().parents[1]
LIDARVEL = str(ROOT / "models" / "lidarvel-yaw-off.pt")


def flyhil(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def test_the_trim_file_carries_the_lockstep_room_trim(tmp_path):
    config = LoopConfig(config="lidarvel", trim=TrimConfig(source="tof", relative_position="readout"))
    trim = room_trim_for(config, WorldConfig())
    path = tmp_path / "trim.toml"
    path.write_text(toml_table("trim", asdict(trim)))
    assert from_toml(TrimConfig, path, "trim") == trim
    still = replace(trim, still_mps=0.05)
    path.write_text(toml_table("trim", asdict(still)))
    assert from_toml(TrimConfig, path, "trim") == still


def test_evaluate_realtime_refuses_a_device_file(tmp_path):
    devices = tmp_path / "devices.toml"
    devices.write_text("")
    r = flyhil("evaluate", "--realtime", "--controller", "pid", "--setting", "yaw_off", "--pairs", "1",
               "--devices", str(devices), "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode != 0 and "--devices is for lockstep flights" in r.stderr


@pytest.mark.slow
def test_fly_realtime_flies_lidarvel_through_the_i2c_server():
    r = flyhil("fly", "--realtime", "--config", "lidarvel", "--controller", LIDARVEL, "--seconds", "6")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "real time, onboard stack in its own process" in r.stdout
    assert "ToF faults" not in r.stdout  # every part booted and answered over the link
    read = re.search(r"ToF read\s+p50 ([\d.]+)", r.stdout)
    assert read and float(read.group(1)) >= 72 * 260 / 400e3 * 1000 / 24  # at least one part's wire time
    error = float(re.search(r"error to target\s+([\d.]+) cm", r.stdout).group(1))
    assert error < 60.0  # airborne near the target (a loose bound: the host is shared and loaded)


@pytest.mark.slow
def test_evaluate_realtime_writes_the_report_and_the_wall_clock_table(tmp_path):
    out = tmp_path / "rt"
    r = flyhil("evaluate", "--realtime", "--controller", LIDARVEL, "--config", "lidarvel", "--setting", "yaw_off",
               "--pairs", "1", "--time-limit", "8", "--out", str(out), timeout=400)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 2 and ",lidarvel," in rows[1] and "onboard process" not in rows[1]
    timing = json.loads((out / "timing.json").read_text())
    assert timing[0]["timing"]["tof_poll"]["n"] > 50 and timing[0]["tof_faults"] == 0
    assert timing[0]["i2c"]["transactions"] > 1000
    table = (out / "timing.md").read_text()
    for row in ("loop period jitter", "ToF ring read", "MSP round trip", "age of lidar", "overruns"):
        assert row in table
    assert "Wall-clock figures" in (out / "report.md").read_text()
