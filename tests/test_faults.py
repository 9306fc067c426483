"""Fault injection, each fault seen from the device's own interface; specs rejected by name; no faults, no change."""

from __future__ import annotations

import errno
import math
import socket

import numpy as np
import pytest
from fc_rig import Rig
from smbus2 import i2c_msg

from harness.faults import FaultSpecError, Injector, parse_fault
from harness.faults.airframe import AirframeFaults
from harness.faults.base import FlightClock
from harness.faults.mocap import MocapFaults
from harness.faults.serial import FaultyLink
from harness.faults.timing import FaultyController
from harness.faults.tof import FaultyBus
from harness.fc.config import FcConfig
from harness.flight import fly
from harness.i2c.bus import I2CBus
from harness.i2c.gpio import EmulatedLines
from harness.mocap.stream import MocapStream
from harness.sim import Pose, Sim, Start
from harness.tof.ring import TofRing
from learner.onboard.drivers.mocap_receiver import MocapReceiver
from learner.onboard.drivers.vl53l1x import TofRingDriver
from learner.onboard.loop import LoopConfig
from learner.onboard.msp import MspFrame, MspParser, encode
from learner.onboard.msp.commands import MSP_API_VERSION


def specs(*raw: dict):
    return [parse_fault(r) for r in raw]


def started(now) -> FlightClock:
    clock = FlightClock(now)
    clock.t0 = 0.0
    return clock


# -- specs ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("raw", "field"),
    [
        ({"kind": "mocap_blackout"}, "kind"),
        ({"kind": "mocap_dropout", "severity": 0.5, "duration_s": -1.0}, "duration_s"),
        ({"kind": "mocap_dropout", "severity": 1.5}, "severity"),
        ({"kind": "mocap_dropout"}, "severity"),
        ({"kind": "mocap_freeze", "severity": 0.5}, "severity"),
        ({"kind": "motor_loss", "severity": 0.5}, "motor"),
        ({"kind": "motor_loss", "severity": 0.5, "motor": 5}, "motor"),
        ({"kind": "tof_fail", "sensor": 2, "colour": "red"}, "colour"),
        ({"kind": "payload", "severity": 0.2, "start_s": 3.0}, "start_s"),
        ({"kind": "wind_gust", "severity": 2.0}, "duration_s"),
    ],
)
def test_bad_fault_specs_name_their_field(raw, field):
    with pytest.raises(FaultSpecError) as e:
        parse_fault(raw)
    assert e.value.field == field
    assert field in str(e.value) or "kind" in str(e.value)


# -- serial ---------------------------------------------------------------------------------------------
def test_a_silent_link_triggers_betaflights_failsafe_in_its_stated_time_and_recovers_after():
    rig = Rig(fc_config=FcConfig(serial_update_rate_hz=100))
    rig.boot_and_arm()
    rig.set(throttle=1540)
    rig.fly(0.3)
    t0 = rig.board.time_s
    rig.pipe = FaultyLink(rig.pipe, started(lambda: rig.board.time_s - t0),
                          specs({"kind": "serial_silent", "duration_s": 0.4}), 0)  # fmt: skip
    lost_at = None

    def watch() -> None:
        nonlocal lost_at
        if lost_at is None and not rig.fc.rx_signal_received:
            lost_at = rig.board.time_s - t0

    rig.fly(0.4, each_step=watch)
    assert lost_at == pytest.approx(0.2, abs=0.02)  # the 200 ms MSP signal timeout, as without faults
    rig.fly(0.1)  # the link is back: frames reach the FC again
    assert rig.fc.rx_signal_received and rig.fc.armed


def test_byte_loss_and_corruption_reach_the_fc_as_fewer_and_changed_bytes_then_stop():
    clock_t = [0.0]
    got: list[bytes] = []

    class Sink:
        def write(self, data: bytes) -> None:
            got.append(data)

        def read(self) -> bytes:
            return b""

    data = bytes(range(200))
    link = FaultyLink(Sink(), started(lambda: clock_t[0]), specs(
        {"kind": "serial_loss", "severity": 0.5, "duration_s": 1.0},
        {"kind": "serial_corrupt", "severity": 0.2, "start_s": 1.0, "duration_s": 1.0}), 3)  # fmt: skip
    link.write(data)
    assert 60 < len(got[-1]) < 140
    clock_t[0] = 1.5
    link.write(data)
    flipped = [bin(a ^ b).count("1") for a, b in zip(data, got[-1], strict=True)]
    assert 15 < sum(f == 1 for f in flipped) < 65 and max(flipped) == 1
    clock_t[0] = 2.0
    link.write(data)
    assert got[-1] == data


def test_corrupted_bytes_make_msp_replies_unreadable():
    rig = Rig()
    rig.pipe = FaultyLink(rig.pipe, started(lambda: rig.board.time_s), specs({"kind": "serial_corrupt",
                          "severity": 1.0}), 0)  # fmt: skip
    parser = MspParser(directions=">!", max_payload=0xFFFF, jumbo=True)
    rig.pipe.write(encode(MspFrame(MSP_API_VERSION, b"", "<")))
    frames = []
    for _ in range(200):
        rig.board.step()
        frames += parser.feed(rig.pipe.read())
    assert not [f for f in frames if f.cmd == MSP_API_VERSION]


# -- LiDAR and I2C --------------------------------------------------------------------------------------
def tof_rig(*raw: dict, position=(0.0, 0.0, 1.0)):
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    ring = TofRing(bus, lines, seed=1)
    ring.set_pose(position, (1.0, 0.0, 0.0, 0.0))
    faulty = FaultyBus(bus, ring, started(lambda: bus.now_s), specs(*raw), 5)
    driver = TofRingDriver(faulty, lines, ring.layout, faulty.sleep)
    driver.boot()
    driver.start()
    return bus, faulty, driver


def poll_at(bus: I2CBus, driver: TofRingDriver, t: float):
    bus.advance_to(t)
    return driver.poll()


def test_i2c_nacks_are_oserrors_at_the_bus_and_end_with_their_window():
    bus, faulty, driver = tof_rig({"kind": "i2c_nack", "severity": 1.0, "start_s": 2.0, "duration_s": 0.5})
    probe = [i2c_msg.write(0x30, b"\x01\x0f"), i2c_msg.read(0x30, 1)]
    bus.advance_to(2.1)
    with pytest.raises(OSError) as e:
        faulty.i2c_rdwr(*probe)
    assert e.value.errno == errno.EREMOTEIO
    assert not poll_at(bus, driver, 2.3).answering.any()
    assert poll_at(bus, driver, 2.7).answering.all()


def test_a_bus_stall_times_out_every_transaction():
    bus, faulty, driver = tof_rig({"kind": "i2c_stall", "start_s": 2.0, "duration_s": 0.3})
    bus.advance_to(2.05)
    with pytest.raises(TimeoutError):
        faulty.i2c_rdwr(i2c_msg.write(0x31, b"\x00\x00"))
    assert not poll_at(bus, driver, 2.2).answering.any()
    assert poll_at(bus, driver, 2.4).answering.all()


def test_single_sensor_faults_fail_error_and_stick_only_that_sensor():
    bus, _faulty, driver = tof_rig(
        {"kind": "tof_fail", "sensor": 3, "start_s": 2.0, "duration_s": 1.0},
        {"kind": "tof_status_error", "sensor": 5, "severity": 1.0, "start_s": 2.0, "duration_s": 1.0},
        {"kind": "tof_stuck", "sensor": 7, "start_s": 2.0, "duration_s": 1.0},
    )
    before = poll_at(bus, driver, 1.9)
    assert np.isfinite(before.ranges_m[[3, 5, 7]]).all()
    during = [poll_at(bus, driver, 2.0 + 0.072 * k) for k in range(1, 6)]
    assert not during[-1].answering[3] and during[-1].answering[[5, 7]].all()
    assert np.isnan(during[-1].ranges_m[5]) and during[-1].status[5] == 2
    assert len({r.ranges_m[7] for r in during}) == 1  # stuck at one value
    assert len({r.ranges_m[8] for r in during}) > 1  # while its neighbour's noise goes on
    after = poll_at(bus, driver, 3.2)
    assert after.answering.all() and np.isfinite(after.ranges_m[[3, 5, 7]]).all()


def test_strong_ambient_light_shortens_the_range():
    bus, _faulty, driver = tof_rig(
        {"kind": "tof_ambient", "severity": 1.0, "start_s": 2.0, "duration_s": 1.0}, position=(1.0, 1.0, 0.4)
    )  # near a corner and the floor: some ranges short
    dark = poll_at(bus, driver, 1.9).ranges_m
    lit = poll_at(bus, driver, 2.2).ranges_m
    assert (dark > 0.73).sum() > 4 and (dark < 0.7).sum() > 2
    assert np.nanmax(lit) <= 0.73 and np.isnan(lit[dark > 0.73]).all()


# -- mocap ----------------------------------------------------------------------------------------------
def mocap_run(*raw: dict, seconds: float = 2.0):
    """Frames the receiver gets over a UDP socket while the stream runs `seconds` with these faults."""
    rx = MocapReceiver("127.0.0.1", 0)

    class Udp:
        def __init__(self) -> None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def __call__(self, data: bytes) -> None:
            self.sock.sendto(data, ("127.0.0.1", rx.port))

    stream = MocapStream(Udp())
    t = [0.0]
    MocapFaults(started(lambda: t[0]), specs(*raw), 2).install(stream)
    samples = []
    for k in range(round(seconds * 1000)):
        t[0] = k / 1000
        x = 0.5 * t[0]  # moving along x at 0.5 m/s
        stream.update(Pose(t[0], (x, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)))
        drone, _ = rx.poll()
        samples += [(t[0], s) for s in drone]
    rx.close()
    return samples


def in_window(samples, lo, hi):
    return [(t, s) for t, s in samples if lo <= t < hi]


def test_a_mocap_dropout_shows_as_missing_packets_at_the_receiver():
    samples = mocap_run({"kind": "mocap_dropout", "severity": 1.0, "start_s": 0.5, "duration_s": 0.5})
    assert len(in_window(samples, 0.0, 0.5)) == pytest.approx(60, abs=2)
    assert len(in_window(samples, 0.52, 1.0)) == 0
    assert len(in_window(samples, 1.02, 1.5)) == pytest.approx(58, abs=2)


def test_mocap_latency_delays_arrival_and_freeze_holds_the_pose():
    lat = mocap_run({"kind": "mocap_latency", "severity": 0.1, "start_s": 0.5, "duration_s": 0.5})
    ages = [t - s.t_s for t, s in in_window(lat, 0.7, 1.0)]
    assert min(ages) >= 0.1 and max(ages) < 0.12
    frozen = mocap_run({"kind": "mocap_freeze", "start_s": 0.5, "duration_s": 0.5})
    held = {s.position_m for _, s in in_window(frozen, 0.52, 1.0)}
    assert len(held) == 1 and next(iter(held))[0] == pytest.approx(0.25, abs=0.01)
    assert next(s.position_m[0] for _, s in in_window(frozen, 1.1, 1.2)) == pytest.approx(0.55, abs=0.01)


def test_a_mocap_jump_offsets_the_pose_and_jitter_moves_the_timestamps():
    jump = mocap_run({"kind": "mocap_jump", "severity": 1.0, "heading_deg": 90.0, "start_s": 0.5, "duration_s": 0.5})
    ys = [s.position_m[1] for _, s in in_window(jump, 0.6, 1.0)]
    assert np.mean(ys) == pytest.approx(1.0, abs=0.01)
    assert abs(in_window(jump, 1.1, 1.2)[0][1].position_m[1]) < 0.01
    jit = mocap_run({"kind": "mocap_jitter", "severity": 0.002})
    stamps = np.array([s.t_s for _, s in jit])
    off = (stamps * 120) - np.round(stamps * 120)
    assert 0.0015 < np.std(off / 120) < 0.003


# -- airframe and battery -------------------------------------------------------------------------------
def hover_sim(*raw: dict, seconds: float = 0.5):
    sim = Sim()
    start = Start(position_m=(0.0, 0.0, 1.2), rotor_speed_rad_s=sim.hover_rotor_speed())
    sim.reset(start)
    faults = AirframeFaults(sim, started(lambda: sim.time_s), specs(*raw), 1)
    for _ in range(round(seconds / sim.config.dt_s)):
        faults.step()
        sim.step((0.5, 0.5, 0.5, 0.5))
    return sim


def test_a_motor_loss_reduces_that_motors_thrust_in_the_sim_until_it_ends():
    nominal = hover_sim().fdm
    lossy = hover_sim({"kind": "motor_loss", "motor": 2, "severity": 0.4}).fdm
    ratio = lossy["motor/thrust-lbf-2"] / nominal["motor/thrust-lbf-2"]
    assert ratio == pytest.approx(0.6, rel=0.01)
    assert lossy["motor/thrust-lbf-1"] == pytest.approx(nominal["motor/thrust-lbf-1"], rel=0.01)
    ended = hover_sim({"kind": "motor_loss", "motor": 2, "severity": 0.4, "duration_s": 0.2}).fdm
    assert ended["motor/health-2"] == 1.0


def test_a_weak_cell_sags_more_under_the_same_load():
    v_ok = hover_sim().state().battery_voltage_v
    weak = hover_sim({"kind": "battery_weak_cell", "severity": 3.0}).state()
    assert v_ok - weak.battery_voltage_v > 0.5


def test_wind_pushes_the_airframe_downwind_and_turbulence_has_its_stated_intensity():
    calm = hover_sim().state().position_m
    blown = hover_sim({"kind": "wind_steady", "severity": 4.0, "heading_deg": 90.0}).state().position_m
    assert blown[1] - calm[1] > 0.05 and abs(blown[0] - calm[0]) < 0.01
    sim = Sim()
    faults = AirframeFaults(
        sim, started(lambda: 0.0), specs({"kind": "wind_turbulence", "severity": 1.0, "length_m": 0.1}), 4
    )
    w = np.array([faults.wind_mps(0.0) for _ in range(80000)])  # 40 s: 400 filter time constants
    assert np.std(w[:, 0]) == pytest.approx(1.0, rel=0.25) and np.std(w[:, 2]) == pytest.approx(0.5, rel=0.25)


# -- timing ---------------------------------------------------------------------------------------------
def test_a_late_cycle_lets_the_world_run_on_before_the_action():
    t = [10.0]

    class Stub:
        def reset(self, goal) -> None:
            pass

        def act(self, obs, committed, goal, measured=None):
            return t[0]

    clock = FlightClock(lambda: t[0])
    late = FaultyController(
        Stub(),
        clock,
        lambda until: t.__setitem__(0, until),
        specs({"kind": "loop_overrun", "severity": 0.05, "start_s": 1.0, "duration_s": 1.0}),
        0,
    )
    late.reset(None)  # fmt: skip
    assert clock.t0 == 10.0 and late.act(None, None, None) == 10.0
    t[0] = 11.5
    assert late.act(None, None, None) == pytest.approx(11.55)
    t[0] = 12.5
    assert late.act(None, None, None) == 12.5


# -- whole flights --------------------------------------------------------------------------------------
def short_flight(faults=(), seed: int = 3, seconds: float = 0.7):
    goal = np.array([0.5, 0.5, 1.0, 1.0, 0.0, 0.0, 0.0])
    loop = LoopConfig(config="lidarvel")
    return fly("pid", loop, Start(position_m=(0.0, 0.0, None)), goal, seconds, seed, land=False, faults=faults)


def test_a_flight_with_the_fault_machinery_installed_but_idle_is_bit_identical():
    late = [{"kind": k, "start_s": 100.0} | ({"severity": 0.01} if k not in ("mocap_freeze", "serial_silent",
            "i2c_stall") else {}) for k in ("mocap_dropout", "mocap_freeze", "mocap_latency", "mocap_jitter",
            "serial_loss", "serial_silent", "i2c_nack", "i2c_stall", "wind_steady", "wind_turbulence",
            "loop_overrun")]  # fmt: skip
    late += [{"kind": "motor_loss", "motor": 1, "severity": 0.5, "start_s": 100.0}]
    plain, machinery = short_flight(), short_flight(specs(*late))
    assert len(plain.records) == len(machinery.records) > 5
    for a, b in zip(plain.records, machinery.records, strict=True):
        assert a.t_s == b.t_s and np.array_equal(a.obs, b.obs, equal_nan=True)
        assert np.array_equal(a.actions, b.actions)
    assert plain.world.sim.state() == machinery.world.sim.state()
    assert not Injector([], 0).specs


def test_a_motor_fault_in_flight_suffers_only_the_flight():
    f = short_flight(specs({"kind": "motor_loss", "motor": 1, "severity": 0.9}, {"kind": "i2c_nack", "severity": 0.3}))
    assert len(f.records) > 5 and math.isfinite(f.world.sim.state().position_m[2])
