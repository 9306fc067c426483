"""The onboard stack in closed loop on the emulated devices: drivers, alignment, PID hover, degradation, recorder."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import types

import numpy as np
import pytest

from harness.flight import fly
from harness.sim import Start
from harness.world import LockstepClock, World, WorldConfig
from learner.onboard.control import CommandShaper, ControlLimits
from learner.onboard.devices import DeviceConfig, EmulatedEndpoints, layout_path, load_device_config, open_devices
from learner.onboard.drivers.msp_client import MspClient
from learner.onboard.episode import load_folder, read_index
from learner.onboard.loop import FlightError, LoopConfig, OnboardLoop
from learner.onboard.msp import commands as msp
from learner.onboard.pid import PidController
from learner.onboard.recorder import episode_from_flight

GOAL = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # hover 1 m over the centre
TARGET = GOAL[:3]


def test_drivers_boot_and_read_through_the_emulated_endpoints():
    world = World(WorldConfig(tof_enabled=False), Start(position_m=(0.4, -0.3, None), rpy_rad=(0, 0, 0.5)))
    world.set_marker((1.0, 1.0, 0.0))
    devices = open_devices(DeviceConfig(), world.endpoints(), tof=False)
    clock = LockstepClock(world)
    client = MspClient(devices.fc)
    assert client.identify(lambda dt: clock.wait_until(clock.now() + dt)) == "BTFL 3.5.7"
    clock.wait_until(0.5)
    drone, marker = devices.mocap.poll()
    assert len(drone) == pytest.approx(0.5 * 120, abs=3)  # 120 Hz, less the 5 ms latency
    s = world.sim.state()
    assert drone[-1].position_m == pytest.approx(s.position_m, abs=2e-3)
    assert np.abs(np.array(drone[-1].quaternion) - np.array(s.quaternion)).max() < 5e-3
    assert marker[-1].position_m == pytest.approx((1.0, 1.0, 0.0), abs=2e-3)
    devices.mocap.close()
    world.close()


def test_real_endpoints_are_built_from_the_drone_config_without_opening_hardware(monkeypatch):
    cfg = load_device_config()
    assert (cfg.fc.endpoint, cfg.fc.baudrate, cfg.tof.bus) == ("/dev/ttyAMA0", 115200, "/dev/i2c-1")
    assert len(set(cfg.tof.xshut_pins)) == 24 and layout_path(cfg.tof.layout).is_file()
    opened = {}
    serial = types.SimpleNamespace(Serial=lambda port, **kw: opened.setdefault("serial", (port, kw)))
    smbus2 = types.SimpleNamespace(SMBus=lambda bus: opened.setdefault("i2c", bus))
    gpiozero = types.SimpleNamespace(
        DigitalOutputDevice=lambda pin, initial_value: opened.setdefault("gpio", []).append(pin)
    )
    for name, module in (("serial", serial), ("smbus2", smbus2), ("gpiozero", gpiozero)):
        monkeypatch.setitem(sys.modules, name, module)
    cfg = DeviceConfig(cfg.fc, cfg.tof, type(cfg.mocap)("udp:127.0.0.1:0"))  # any free port for the test
    devices = open_devices(cfg)
    assert opened["serial"] == ("/dev/ttyAMA0", {"baudrate": 115200, "timeout": 0, "write_timeout": 1.0})
    assert opened["i2c"] == "/dev/i2c-1" and opened["gpio"] == list(cfg.tof.xshut_pins)
    devices.mocap.close()


def test_a_missing_emulated_device_is_named():
    with pytest.raises(ValueError, match=r"fc\.endpoint is 'emulated'"):
        open_devices(DeviceConfig(), EmulatedEndpoints(mocap_port=1))
    with pytest.raises(ValueError, match=r"tof\.xshut_pins"):
        DeviceConfig(tof=type(DeviceConfig().tof)(bus="/dev/i2c-1"))


@contextlib.contextmanager
def armed_loop(controller=None):
    """A world with the drone on the floor at the centre, and the onboard loop booted and armed on it.
    Without a controller, the PID flies."""
    world = World(WorldConfig(tof_enabled=False), Start(position_m=(0.0, 0.0, None)))
    devices = open_devices(DeviceConfig(), world.endpoints(), tof=False)
    loop = OnboardLoop(devices, LockstepClock(world), LoopConfig(), controller or PidController())
    loop.boot()
    loop.arm()
    try:
        yield world, loop
    finally:
        devices.mocap.close()
        world.close()


@pytest.fixture(scope="module")
def pid_flight():
    return fly("pid", LoopConfig(), Start(position_m=(0.5, -0.5, None)), GOAL, 12.0, seed=3)


def test_pid_takes_off_and_holds_a_hover_within_10_cm_for_5_s(pid_flight):
    t = np.array([r.t_s for r in pid_flight.records])
    p = np.stack([r.position for r in pid_flight.records])
    assert p[0, 2] < 0.1  # it started on the floor
    last = t > t[-1] - 5.0
    assert np.linalg.norm(p[last] - TARGET, axis=1).max() < 0.10
    assert not any(r.stale for r in pid_flight.records[5:])
    assert all(r.armed for r in pid_flight.records[2:])


def test_link_budget_every_telemetry_request_is_answered(pid_flight):
    """Each 9 ms tick asks for the attitude and the IMU; at 115200 baud and 1000 Hz serial all answers come."""
    loop = pid_flight.loop
    ticks = len(loop.streams.raw["rc"])
    assert len(loop.streams.raw["imu_attitude"]) >= ticks - 2
    assert len(loop.streams.raw["imu_acc"]) >= ticks - 2
    assert loop.msp.errors == []


class OneRollStep:
    """Outputs roll +0.5 for the whole interval chosen at step `n`, zero otherwise."""

    def __init__(self, n: int) -> None:
        self.n, self.k = n, 0

    def reset(self, goal):
        self.k = 0

    def act(self, obs, committed, goal, measured=None):
        out = np.zeros((8, 4))
        if self.k == self.n:
            out[:, 0] = 0.5
        self.k += 1
        return out


def test_alignment_an_action_chosen_at_t_is_flown_in_t_plus_1_and_seen_in_obs_t_plus_2():
    with armed_loop(OneRollStep(n=10)) as (_, loop):
        records = loop.fly(2.0, GOAL)
    rolls = [float(np.abs(r.actions[:, 0]).max()) for r in records]
    # Chosen at step 10, flown (recorded as actions[t]) at step 11 and nowhere else.
    assert [i for i, v in enumerate(rolls) if v > 0] == [11]
    rc = np.stack(loop.streams.raw["rc"])
    first_roll_us = rc[rc[:, 1] > 1500][0, 0]
    assert records[11].t_s <= first_roll_us < records[11].t_s + 0.009
    # The FC's attitude answers in obs[12] (the window (t11, t12]), not in obs[11].
    roll_col = loop.streams.pre.slices["imu_attitude"][0]
    obs_roll = [float(np.abs(r.obs[roll_col : roll_col + 24 : 3]).max()) for r in records]
    assert obs_roll[11] < 0.1 / 180 and obs_roll[12] > 0.8 / 180  # degrees, normalised by 180


class SlowPid(PidController):
    """The PID, taking `work_s` of the loop's clock to choose each interval's actions (a slow step)."""

    def __init__(self, work_s: float) -> None:
        super().__init__()
        self.work_s, self.clock = work_s, None

    def act(self, obs, committed, goal, measured=None):
        self.clock.wait_until(self.clock.now() + self.work_s)
        return super().act(obs, committed, goal, measured)


def test_a_step_longer_than_its_interval_delays_the_next_one_instead_of_building_up_lag():
    """A 100 ms step on a 72 ms interval: each interval starts when the last step's work is done, so the loop
    stays within a tick of its clock, where chasing the old schedule would fall 28 ms further behind a step."""
    slow = SlowPid(work_s=0.100)
    with armed_loop(slow) as (_, loop):
        slow.clock = loop.clock
        records = loop.fly(3.0, GOAL)
        lag = loop.clock.now() - records[-1].t_s
    starts = np.diff([r.t_s for r in records])
    assert len(records) == round(3.0 / 0.072)
    assert starts.min() > 0.100 - 1e-9  # each interval waited for the step before it
    assert lag < 0.100 + 0.009 * 8  # the last step's work and its interval's ticks, not 41 steps of 28 ms


def test_mocap_dropout_is_flagged_then_hovers_then_lands():
    with armed_loop() as (world, loop):
        loop.fly(6.0, GOAL)  # up and hovering
        world.mocap._send = lambda data: None  # the tracker's WiFi relay goes quiet
        records = loop.fly(6.0, GOAL)
        modes = [r.safe_mode for r in records]
        assert "mocap_pose" in records[2].stale
        assert "hover" in modes and modes[-1] == "land"
        assert world.sim.state().position_m[2] < 0.2  # it came down instead of flying blind


class DivergingPid(PidController):
    """The PID until `after_s` of flight, then NaN actions, as a learnt controller's diverged filter gives."""

    def __init__(self, after_s: float) -> None:
        super().__init__()
        self.after_s, self.t0 = after_s, None

    def act(self, obs, committed, goal, measured=None):
        actions = super().act(obs, committed, goal, measured)
        self.t0 = measured.t_s if self.t0 is None else self.t0
        return np.full_like(actions, np.nan) if measured.t_s - self.t0 >= self.after_s else actions


def test_a_controller_that_returns_nan_lands_the_drone_and_the_flight_says_why():
    with armed_loop(DivergingPid(after_s=4.0)) as (world, loop):
        records = loop.fly(12.0, GOAL)
        modes = [r.safe_mode for r in records]
        faulted = modes.index("land")
        assert 3.9 < records[faulted].t_s - records[0].t_s < 4.2  # the first NaN step
        assert set(modes[faulted:]) == {"land"} and not any(modes[:faulted])  # latched: never asked again
        assert loop.controller_fault == f"the controller returned NaN or inf actions at {records[faulted].t_s:.3f} s"
        assert all(np.isfinite(r.actions).all() for r in records)  # nothing non-finite reached the FC
        assert world.sim.state().position_m[2] < 0.2 and len(records) < round(12.0 / 0.072)  # down, and ended
        loop.controller.after_s = np.inf
        loop.fly(1.0, GOAL)
        assert loop.controller_fault == ""  # a new flight starts clean


def test_a_recorded_flight_that_landed_on_nan_actions_keeps_its_steps_and_says_why():
    flight = fly("controllers:NanController", LoopConfig(), Start(position_m=(0.0, 0.0, None)), GOAL, 6.0, seed=1)
    ep = episode_from_flight("nan", flight.loop, flight.records, 1, False, {})
    assert ep.meta["controller_fault"].startswith("the controller returned NaN or inf actions at")
    assert 5 <= len(ep) < round(6.0 / 0.072) and ep.meta["safe_mode_steps"] >= 1 and ep.meta["stale_steps"] == 0
    assert np.isfinite(ep.actions).all() and np.isfinite(ep.obs).all()


def test_a_dead_fc_link_ends_the_flight_naming_it():
    with armed_loop() as (world, loop):
        world.board.fc.port = None  # the UART wire comes off
        with pytest.raises(FlightError, match="flight controller stopped answering"):
            loop.fly(3.0, GOAL)


def test_garbage_on_the_link_is_dropped_and_the_flight_goes_on():
    world = World(WorldConfig(tof_enabled=False), Start(position_m=(0.0, 0.0, None)))
    devices = open_devices(DeviceConfig(), world.endpoints(), tof=False)
    client = MspClient(devices.fc)
    clock = LockstepClock(world)
    rng = np.random.default_rng(0)
    world.pipe.write(bytes(rng.integers(0, 256, 300, dtype=np.uint8)))  # line noise towards the FC
    clock.wait_until(0.1)
    client.replies()
    assert client.identify(lambda dt: clock.wait_until(clock.now() + dt)) == "BTFL 3.5.7"
    client.send(msp.MSP_ATTITUDE)
    clock.wait_until(clock.now() + 0.02)
    assert [f.cmd for f in client.replies()] == [msp.MSP_ATTITUDE]
    devices.mocap.close()
    world.close()


def test_collect_survives_kill_9_and_resumes(tmp_path):
    out = tmp_path / "data"
    cmd = [
        sys.executable,
        "-m",
        "harness.cli",
        "collect",
        "--minutes",
        "1",
        "--episode-seconds",
        "10",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(read_index(out)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # into the next episode
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = read_index(out)
    assert len(kept) >= 2
    assert {e.name for e in load_folder(out)} == set(kept)  # every indexed episode is whole
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    episodes = load_folder(out)
    assert len(episodes) == 6
    ep = episodes[0]
    assert ep.obs.shape[1] == 145 and ep.actions.shape[1:] == (8, 4)
    assert {"imu_attitude", "mocap_pose", "rc", "battery"} <= set(ep.raw)
    assert ep.meta["code_version"] and ep.seed == 0


def test_realtime_mode_flies_a_10_s_hover_with_the_onboard_stack_in_its_own_process():
    cmd = [sys.executable, "-m", "harness.cli", "fly", "--realtime", "--seconds", "10", "--start", "0.3", "0.3"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "own process" in out.stdout
    err_cm = float(out.stdout.split("error to target")[1].split("cm")[0])
    assert err_cm < 10.0


def test_the_onboard_program_reports_a_missing_fc_clearly(tmp_path):
    devices = tmp_path / "devices.toml"
    devices.write_text('[fc]\nendpoint = "/dev/nonexistent-tty"\n\n[mocap]\nendpoint = "udp:127.0.0.1:0"\n')
    out = subprocess.run([sys.executable, "-m", "learner.onboard", "--devices", str(devices)],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode != 0
    assert "/dev/nonexistent-tty" in out.stderr + out.stdout


def test_exploration_flights_reach_fast_speeds_and_answer_their_commands_one_interval_late(tmp_path):
    """The exploration must show the model the speeds a learnt policy reaches (and braking from them), without
    touching a wall; and the recorded actions drive the data with the delay the training config assumes."""
    from harness.collection import collect
    from learner.model.inputs import DataConfig
    from learner.onboard.pid import ExplorationConfig
    from learner.training.windows import estimate_action_delay

    collect(tmp_path, "mocapvel", 1.0, episode_seconds=30.0, seed=3)
    episodes = load_folder(tmp_path)
    v = np.concatenate([e.velocity for e in episodes])
    p = np.concatenate([e.position for e in episodes])
    assert np.percentile(np.linalg.norm(v[:, :2], axis=1), 99) > 1.0
    assert np.percentile(np.abs(v[:, 2]), 99) > 0.6
    assert np.all(np.linalg.norm(v[:, :2], axis=1) < ExplorationConfig().max_speed_mps + 0.6)
    assert np.abs(p[:, :2]).max() < 1.5 - 0.2 and p[:, 2].max() < 2.4 - 0.4  # clear of the walls and ceiling
    residuals = estimate_action_delay(episodes, DataConfig().streams)
    assert min(residuals, key=residuals.get) == DataConfig().action_delay == 1


def test_a_roll_step_reaches_the_stick_over_six_sub_actions_54_ms() -> None:
    shaper = CommandShaper(ControlLimits(roll=0.4))
    for _ in range(6):
        shaper(np.zeros(4))  # hovering, level
    pulses = [shaper(np.array([1.0, 0.0, 0.7, 0.0]))[1] for _ in range(8)]
    # 1500 + 500 * 0.4 * k / 6 for the k-th sub-action, rounded; yaw (last) stays centred, yaw being disabled.
    assert [p[0] for p in pulses] == [1533, 1567, 1600, 1633, 1667, 1700, 1700, 1700]
    assert {p[3] for p in pulses} == {1500} and {p[2] for p in pulses} == {1500}
