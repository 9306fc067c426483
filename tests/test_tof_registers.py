"""The VL53L1X at register level, driven by a ULD-style driver (tests/tof_driver.py) over the emulated bus."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from smbus2 import i2c_msg
from tof_driver import UldStyleDriver

from harness.i2c import EmulatedLines, I2CBus
from harness.tof import TofModelConfig, TofRing
from harness.tof.registers import ULD_BUDGETS_MS, decode_timeout_mclks, macro_period_us

QUIET = TofModelConfig(noise_floor_mm=0.0, noise_mm_per_m=0.0, offset_sigma_mm=0.0)


def make_ring(config: TofModelConfig = QUIET) -> tuple[I2CBus, EmulatedLines, TofRing]:
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)  # pulled up: every sensor powers up at 0x29 together
    ring = TofRing(bus, lines, config=config)
    ring.set_pose((0.0, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))
    return bus, lines, ring


def boot_ring(bus: I2CBus, lines: EmulatedLines) -> list[UldStyleDriver]:
    """The multi-sensor boot: all XSHUT low, then one at a time up, wait for boot, give it its address."""
    for line in range(24):
        lines.write(line, False)
    drivers = []
    for line in range(24):
        lines.write(line, True)
        d = UldStyleDriver(bus)
        while not d.boot_state():
            bus.sleep(0.0002)
        d.set_i2c_address((0x30 + line) << 1)
        drivers.append(d)
    return drivers


def one_sensor(combined: bool = True) -> tuple[I2CBus, UldStyleDriver]:
    bus, lines, _ = make_ring()
    for line in range(1, 24):
        lines.write(line, False)
    d = UldStyleDriver(bus, combined=combined)
    bus.sleep(0.002)
    return bus, d


def test_ring_boot_with_24_xshut_lines_ends_with_24_distinct_addresses():
    bus, lines, _ = make_ring()
    drivers = boot_ring(bus, lines)
    addresses = {d.address for d in drivers}
    assert addresses == set(range(0x30, 0x48))
    for d in drivers:
        bus.write_quick(d.address)  # each answers at its own address
        assert d.sensor_id() == 0xEACC
    with pytest.raises(OSError):
        bus.write_quick(0x29)  # and none is left at the default


def test_boot_takes_1_2_ms_after_xshut_rises_and_xshut_low_forgets_the_address():
    bus, lines, _ = make_ring()
    for line in range(24):
        lines.write(line, False)
    with pytest.raises(OSError):
        bus.write_quick(0x29)
    lines.write(0, True)
    d = UldStyleDriver(bus)
    t_up = bus.now_s
    while not d.boot_state():
        bus.sleep(0.0001)
    assert 0.0012 <= bus.now_s - t_up < 0.0012 + 0.0003
    d.set_i2c_address(0x52 << 1)
    lines.write(0, False)
    lines.write(0, True)
    bus.sleep(0.002)
    with pytest.raises(OSError):
        bus.write_quick(0x52)
    assert UldStyleDriver(bus).sensor_id() == 0xEACC


@pytest.mark.parametrize("combined", [True, False])
def test_identity_and_unknown_registers_read_reset_values_and_read_only_writes_do_nothing(combined):
    _, d = one_sensor(combined)
    assert d.sensor_id() == 0xEACC
    assert d.rd8(0x0111) == 0x10
    assert d.read(0x0F20, 4) == bytes(4)  # an index no driver configures reads its reset value, 0
    d.wr16(0x010F, 0x1234)  # identification belongs to the part
    assert d.sensor_id() == 0xEACC
    assert d.rd16(0x00DE) & 0x3FF == 37  # RESULT__OSC_CALIBRATE_VAL


def test_interrupt_polarity_powers_up_active_low_and_the_uld_block_makes_it_active_high():
    _bus, d = one_sensor()
    assert d.rd8(0x0030) & 0x10  # as Pololu-style drivers assume: ready when GPIO__TIO_HV_STATUS bit0 == 0
    assert d.rd8(0x0031) & 0x01 == 1  # idle line, active low
    d.sensor_init()
    assert d.interrupt_polarity() == 1
    assert not d.data_ready()
    d.start_ranging()
    d.wait_data_ready()
    assert d.rd8(0x0031) & 0x01 == 1
    d.wr8(0x0030, d.rd8(0x0030) | 0x10)  # flip to active low: the line level inverts, data stays ready
    assert d.rd8(0x0031) & 0x01 == 0 and d.data_ready()


ULD_BUDGETS = [(1, 15), (1, 20), (1, 33), (1, 50), (1, 100), (2, 20), (2, 33), (2, 50), (2, 100), (2, 200)]


@pytest.mark.parametrize(("mode", "budget_ms"), ULD_BUDGETS)
def test_data_ready_arrives_one_timing_budget_after_start(mode, budget_ms):
    bus, d = one_sensor()
    d.sensor_init()
    d.set_distance_mode(mode)
    d.set_timing_budget_ms(budget_ms)
    assert d.timing_budget_ms() == budget_ms
    d.set_inter_measurement_ms(budget_ms + 5)
    d.start_ranging()
    t_start = bus.now_s
    t_ready = d.wait_data_ready(poll_s=0.0002)
    assert budget_ms / 1000 <= t_ready - t_start <= budget_ms / 1000 + 0.0006


def test_timed_ranging_repeats_at_the_inter_measurement_period():
    bus, d = one_sensor()
    d.sensor_init()
    d.set_distance_mode(2)
    d.set_timing_budget_ms(50)
    d.set_inter_measurement_ms(100)
    d.start_ranging()
    t0 = bus.now_s
    times, counts = [], []
    for _ in range(4):
        times.append(d.wait_data_ready(poll_s=0.0002) - t0)
        counts.append(d.rd8(0x008B))
        d.clear_interrupt()
    assert times == pytest.approx([0.05, 0.15, 0.25, 0.35], abs=0.0006)
    assert counts == [0, 1, 2, 3]  # RESULT__STREAM_COUNT


def test_every_ranging_after_a_start_is_rangecomplete_with_the_stream_count_from_0():
    # Drivers on the full API call the first one "no wrap check" from its stream count 0, host-side.
    _, d = one_sensor()
    d.sensor_init()
    for _ in range(2):
        d.start_ranging()
        seen = []
        for _ in range(3):
            d.wait_data_ready()
            seen.append((d.rd8(0x0089) & 0x1F, d.rd8(0x008B)))
            d.clear_interrupt()
        d.stop_ranging()
        assert seen == [(9, 0), (9, 1), (9, 2)]


def test_an_uncleared_interrupt_holds_the_result_and_stop_stops():
    bus, d = one_sensor()
    d.sensor_init()
    d.set_inter_measurement_ms(60)
    d.start_ranging()
    d.wait_data_ready()
    count = d.rd8(0x008B)
    bus.sleep(0.5)  # several periods pass without a clear
    assert d.rd8(0x008B) == count
    d.clear_interrupt()
    d.wait_data_ready()
    assert d.rd8(0x008B) == count + 1
    d.clear_interrupt()
    d.stop_ranging()
    bus.sleep(0.5)
    assert not d.data_ready()


def test_a_budget_written_while_ranging_applies_from_the_next_ranging():
    bus, d = one_sensor()
    d.sensor_init()
    d.set_distance_mode(2)
    d.set_timing_budget_ms(100)
    d.wr8(0x0087, 0x20)  # back to back
    t0 = bus.now_s
    bus.sleep(0.01)
    d.set_timing_budget_ms(50)  # mid-ranging
    t1 = d.wait_data_ready(poll_s=0.0002)
    assert t1 - t0 == pytest.approx(0.100, abs=0.0006)
    d.clear_interrupt()
    t2 = d.wait_data_ready(poll_s=0.0002)
    assert t2 - t0 == pytest.approx(0.150, abs=0.0006)


def test_single_shot_ranges_once():
    bus, d = one_sensor()
    d.sensor_init()
    d.clear_interrupt()
    d.wr8(0x0087, 0x10)
    d.wait_data_ready()
    d.clear_interrupt()
    bus.sleep(1.0)
    assert not d.data_ready()


def test_soft_reset_reboots_to_the_default_address_and_reset_values():
    bus, d = one_sensor()
    d.sensor_init()
    d.set_i2c_address(0x31 << 1)
    d.wr8(0x0000, 0x00)
    bus.sleep(0.0001)
    d.wr8(0x0000, 0x01)
    d2 = UldStyleDriver(bus)
    assert d2.boot_state() == 0
    bus.sleep(0.0013)
    assert d2.boot_state() == 1
    assert d2.rd8(0x0030) == 0x11  # back to the power-on value
    with pytest.raises(OSError):
        bus.write_quick(0x31)


def test_full_api_reference_spad_test_completes_through_test_mode_ctrl():
    bus, d = one_sensor()
    d.wr8(0x0083, 0x01)  # POWER_MANAGEMENT__GO1_POWER_FORCE
    d.wr8(0x0027, 0x08)  # TEST_MODE__CTRL: start the reference-SPAD characterisation
    polarity_active_high = not d.rd8(0x0030) & 0x10
    t0 = bus.now_s
    while (d.rd8(0x0031) & 0x01) != polarity_active_high:  # the full API's is_new_data_ready
        assert bus.now_s - t0 < 1.0
        bus.sleep(0.001)
    status, _report = d.read(0x0089, 2)
    assert status & 0x1F not in (14, 15, 16)  # REFSPADCHAR NOTENOUGHDPADS / MORETHANTARGET / LESSTHANTARGET
    num_spads, location = d.read(0x00D9, 2)
    assert 0 < num_spads <= 44 and location <= 2
    enables = d.read(0x00AC, 6)
    d.write(0x0014, bytes([num_spads, location]))
    d.write(0x000D, enables)
    d.clear_interrupt()
    d.wr8(0x0027, 0x00)
    d.wr8(0x0083, 0x00)
    assert (d.rd8(0x0031) & 0x01) != polarity_active_high


def encode_timeout(mclks: int) -> int:
    """The part's timeout encoding, (LSB << MSB) + 1 macro periods, computed as a full-API driver does."""
    ls, ms = max(mclks - 1, 0), 0
    while ls > 0xFF:
        ls >>= 1
        ms += 1
    return ms << 8 | ls


@settings(max_examples=15, deadline=None)
@given(budget_ms=st.integers(20, 500))
def test_timeouts_a_driver_computes_from_the_fast_oscillator_give_their_budget(budget_ms):
    # Pololu's and the full API's way: half of (budget - 4528 us) in each of phases A and B.
    bus, d = one_sensor()
    d.sensor_init()
    osc = d.rd16(0x0006)
    phase_us = (budget_ms * 1000 - 4528) / 2
    words, phases = [], []
    for vcsel_reg, index in ((0x0F, 0x005E), (0x0D, 0x0061)):
        d.wr8(index + 2, vcsel_reg)  # RANGE_CONFIG__VCSEL_PERIOD_A/_B sit two bytes after their timeout
        mclks = round(phase_us / macro_period_us(vcsel_reg, osc))
        words.append(encode_timeout(mclks))
        d.wr16(index, words[-1])
        phases.append(decode_timeout_mclks(words[-1]) * macro_period_us(vcsel_reg, osc))
    uld_ms = ULD_BUDGETS_MS["long"].get(tuple(words))
    if uld_ms is None:
        expected_s = (sum(phases) + 4528) / 1e6
        assert expected_s == pytest.approx(budget_ms / 1000, rel=0.01)  # encoding rounds a little
    else:  # 453 ms computes the ULD's 500 ms words, and those range for the ULD's budget (timing_budget_s)
        expected_s = uld_ms / 1000
    d.wr8(0x0087, 0x10)
    t0 = bus.now_s
    t = d.wait_data_ready(poll_s=0.0002)
    assert expected_s <= t - t0 <= expected_s + 0.0006


def test_distance_window_interrupt_only_fires_inside_the_window():
    bus, d = one_sensor()  # side_000 at the cage centre sees the east wall 1425 mm away
    d.sensor_init()
    d.wr8(0x0046, 0x03)  # in-window mode, bit5 (new sample ready) cleared
    d.wr16(0x0074, 1000)  # SYSTEM__THRESH_LOW
    d.wr16(0x0072, 1200)  # SYSTEM__THRESH_HIGH
    d.start_ranging()
    bus.sleep(0.5)
    assert not d.data_ready()
    d.wr16(0x0072, 2000)  # applies to the next ranging
    d.wait_data_ready()
    assert d.result()["distance_mm"] == pytest.approx(1425, abs=1)


def test_bus_reads_after_combined_and_separate_transactions_give_the_same_result():
    values = []
    for combined in (True, False):
        _bus, d = one_sensor(combined)
        d.sensor_init()
        d.start_ranging()
        d.wait_data_ready()
        d.clear_interrupt()
        d.wait_data_ready()
        values.append(d.result())
    assert values[0] == values[1]


def test_a_result_burst_read_spans_the_result_registers():
    bus, d = one_sensor()
    d.sensor_init()
    d.start_ranging()
    d.wait_data_ready()
    r = i2c_msg.read(0x29, 133)  # the full API's system + core + debug results, from 0x0088
    bus.i2c_rdwr(i2c_msg.write(0x29, [0x00, 0x88]), r)
    data = bytes(r)
    assert int.from_bytes(data[0x96 - 0x88 : 0x98 - 0x88], "big") == d.result()["distance_mm"]


def test_a_full_api_style_bring_up_works_without_touching_the_interrupt_polarity():
    # As drivers derived from ST's full API do it (Pololu's library and its ports): soft reset, boot poll,
    # timeouts computed from the part's oscillator, timed ranging, data ready as TIO bit0 == 0 (the
    # power-on active-low polarity), the 17-byte result, and the API's 2011/2048 range gain.
    bus, d = one_sensor()
    d.wr8(0x0000, 0x00)
    bus.sleep(0.0001)
    d.wr8(0x0000, 0x01)
    bus.sleep(0.001)
    while not d.rd8(0x00E5) & 0x01:
        bus.sleep(0.0002)
    assert d.rd16(0x010F) == 0xEACC
    osc, cal = d.rd16(0x0006), d.rd16(0x00DE)
    phase_us = (50_000 - 4528) / 2
    for vcsel_reg, index in ((0x0F, 0x005E), (0x0D, 0x0061)):
        d.wr8(index + 2, vcsel_reg)
        d.wr16(index, encode_timeout(round(phase_us / macro_period_us(vcsel_reg, osc))))
    d.wr16(0x001E, d.rd16(0x0022) * 4)  # ALGO__PART_TO_PART_RANGE_OFFSET_MM from MM_CONFIG__OUTER_OFFSET_MM
    d.wr32(0x006C, 60 * cal)
    d.wr8(0x0086, 0x01)
    d.wr8(0x0087, 0x40)
    for _ in range(2):
        t0 = bus.now_s
        while d.rd8(0x0031) & 0x01:
            assert bus.now_s - t0 < 1.0
            bus.sleep(0.001)
        res = d.read(0x0089, 17)
        d.wr8(0x0086, 0x01)
    assert res[0] & 0x1F == 9 and res[3] > 0  # valid, and a nonzero SPAD count (0x8C) to divide by
    range_mm = ((res[13] << 8 | res[14]) * 2011 + 0x0400) // 0x0800
    assert range_mm == pytest.approx(1425 * 2011 / 2048, abs=2)  # side_000 at the centre: 1.425 m to the foil


def test_a_configuration_block_ending_in_mode_start_starts_ranging_and_keeps_the_address():
    # The full API's init_and_start_range writes everything from 0x0001 to SYSTEM__MODE_START in one burst,
    # the device address included (with the value it read at init).
    _bus, d = one_sensor()
    d.set_i2c_address(0x33 << 1)
    block = bytearray(d.read(0x0001, 0x0087))
    block[0x0086 - 0x0001] = 0x01  # SYSTEM__INTERRUPT_CLEAR
    block[0x0087 - 0x0001] = 0x40  # SYSTEM__MODE_START: timed
    d.write(0x0001, bytes(block))
    d.wait_data_ready()
    assert d.address == 0x33 and d.rd8(0x0001) == 0x33
