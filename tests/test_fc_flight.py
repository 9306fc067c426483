"""The emulated FC flying the airframe: arming rules, hover, angle steps, yaw rate, failsafe timeline."""

from __future__ import annotations

import math

import pytest
from fc_rig import Rig

from harness.fc.betaflight import MIXER_QUADX, apply_betaflight_rates
from harness.fc.boxes import arming_disable_flag_names
from harness.fc.config import FcConfig


@pytest.fixture(scope="module")
def hovering() -> Rig:
    """Armed, lifted off at full throttle for a moment, then centre stick."""
    rig = Rig()
    rig.boot_and_arm()
    rig.set(throttle=1540)
    rig.fly(0.4)
    rig.set(throttle=1500)
    rig.fly(1.5)
    return rig


def test_arming_rules() -> None:
    rig = Rig()
    rig.set(throttle=1000, arm=True)  # switch on from boot
    rig.fly(1.0)
    flags = arming_disable_flag_names(rig.fc.arming_disable_flags)
    assert not rig.fc.armed and {"BOOTGRACE", "ARMSWITCH"} <= set(flags)
    rig.fly(5.0)  # grace over, but the switch was on while blocked: it must be toggled
    assert not rig.fc.armed and "ARMSWITCH" in arming_disable_flag_names(rig.fc.arming_disable_flags)
    rig.set(throttle=1300, arm=False)
    rig.fly(0.1)
    assert "THROTTLE" in arming_disable_flag_names(rig.fc.arming_disable_flags)
    rig.set(throttle=1300, arm=True)
    rig.fly(0.1)
    assert not rig.fc.armed
    rig.set(throttle=1000, arm=False)
    rig.fly(0.1)
    assert rig.fc.arming_disable_flags == 0
    rig.set(throttle=1000, arm=True)
    rig.fly(0.1)
    assert rig.fc.armed and rig.fc.angle_mode


def test_tilt_blocks_arming() -> None:
    # small_angle 0: even level is "too tilted" (cos 0 = 1 is never exceeded), so ANGLE blocks arming.
    rig = Rig(fc_config=FcConfig(small_angle=0))
    rig.set(throttle=1000, arm=False)
    rig.fly(0.3)
    assert "ANGLE" in arming_disable_flag_names(rig.fc.arming_disable_flags)


def test_hover_at_centre_stick(hovering: Rig) -> None:
    z0 = hovering.sim.state().position_m[2]
    hovering.fly(2.0)
    s = hovering.sim.state()
    assert 0.3 < s.position_m[2] < 2.35  # flying, off the floor and below the ceiling
    # "a throttle application of 0 approximately keeps the drone hovering": the centre stick's command is within
    # 0.5 % of the trimmed hover command, so the drone drifts at well under a tenth of its full-throttle climb.
    assert abs(s.position_m[2] - z0) / 2.0 < 0.4
    assert abs(s.velocity_mps[2]) < 0.4
    assert abs(math.degrees(s.rpy_rad[0])) < 2 and abs(math.degrees(s.rpy_rad[1])) < 2


def test_angle_step_response(hovering: Rig) -> None:
    rig = hovering
    rig.set(roll=1750, throttle=1500)  # half stick: 27.5 degrees of the 55 degree limit
    roll = []
    rig.fly(0.6, each_step=lambda: roll.append(math.degrees(rig.sim.state().rpy_rad[0])))
    target = 27.5
    bf_roll = roll  # cage roll (FLU body about x forward) + is right wing down, as Betaflight's
    t90 = next(i for i, r in enumerate(bf_roll) if r > 0.9 * target) * 0.0005
    assert t90 < 0.5  # 90 % of the target angle within 500 ms (RC interpolation, level gain 5, rate loop)
    assert max(bf_roll) < target * 1.1  # little overshoot
    assert abs(bf_roll[-1] - target) < 3.0  # settled at the target (estimate vs truth, acc bias calibrated out)
    rig.set(throttle=1500)
    rig.fly(1.0)


def test_yaw_rate_at_full_stick(hovering: Rig) -> None:
    assert apply_betaflight_rates(1.0, 100, 0, 70) == pytest.approx(666.67, abs=0.01)
    rig = hovering
    rig.set(yaw=2000, throttle=1500)
    rig.fly(0.3)
    assert rig.fc.setpoint_rate[2] == pytest.approx(-666.67, abs=0.01)  # stick right: negative = nose right
    assert rig.sim.state().body_rates_rps[2] < math.radians(-200)  # and the airframe turns that way, fast
    rig.set(throttle=1500)
    rig.fly(1.0)


def test_mixer_table_matches_hand_written_rows() -> None:
    # _loop.c (pid_and_mix) writes MIXER_QUADX out by hand; roll + on the left motors, pitch + on the rear, props in.
    assert MIXER_QUADX == ((1, -1, 1, -1), (1, -1, -1, 1), (1, 1, 1, 1), (1, 1, -1, -1))


def test_failsafe_timeline() -> None:
    # Stock 3.5's serial task rate (100 Hz), for which this timeline was checked against the source.
    rig = Rig(fc_config=FcConfig(serial_update_rate_hz=100))
    rig.boot_and_arm()
    rig.set(throttle=1540)
    rig.fly(0.5)
    rig.sending = False  # the link goes quiet at t0
    events: dict[str, float] = {}
    t0 = rig.board.time_s

    def watch() -> None:
        t = rig.board.time_s - t0
        fc = rig.fc
        if "signal_lost" not in events and not fc.rx_signal_received:
            events["signal_lost"] = t
        if "fail_values" not in events and fc.rc_data[3] == 885 and fc.rc_data[0] == 1500:
            events["fail_values"] = t
        if "disarmed" not in events and not fc.armed:
            events["disarmed"] = t

    rig.fly(1.2, each_step=watch)
    # 200 ms MSP signal timeout; channels held 300 ms past the last good evaluation; then rxfail values
    # (throttle 885, sticks centred); failsafe stage 2 (DROP: disarm) failsafe_delay + 200 ms = 600 ms later.
    assert events["signal_lost"] == pytest.approx(0.2, abs=0.02)
    assert events["fail_values"] == pytest.approx(0.5, abs=0.03)
    # While held, the flight channels still count as valid data, so "bad data" starts with the fail values.
    assert events["disarmed"] - events["fail_values"] == pytest.approx(0.6, abs=0.03)
    assert {"RXLOSS", "FAILSAFE"} <= set(arming_disable_flag_names(rig.fc.arming_disable_flags))
    rig.sending = True
    rig.set(throttle=1000, arm=False)
    rig.fly(2.0)
    assert "FAILSAFE" in arming_disable_flag_names(rig.fc.arming_disable_flags)  # needs 3 s of good data
    rig.fly(1.5)
    assert rig.fc.arming_disable_flags == 0


def test_same_seed_bit_identical_flight() -> None:
    def flight(seed: int) -> tuple:
        rig = Rig(seed=seed)
        rig.boot_and_arm()
        rig.set(throttle=1700, pitch=1600)
        rig.fly(0.5)
        return rig.sim.state().position_m + tuple(rig.fc.attitude)

    assert flight(1) == flight(1)
