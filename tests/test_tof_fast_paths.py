"""The ToF path's shortcuts change nothing a driver can see. The ring's rangings worked out together, and later,
are the rangings each part would have made alone at once: range_many gives each row what range_once gives it to
the bit, and a ring whose parts wait for their optics until the host looks answers every read with the bytes of a
ring whose parts measure at the end of each ranging. A part's ranging configuration, read once and kept, is the
one its registers hold after any write; the bus's map of who answers where follows every address change; and the
world's ring, which reads the body pose only when a ranging or a caller needs it, ranges as one that reads it at
every update."""

from __future__ import annotations

import contextlib

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from harness.cage import CageConfig
from harness.i2c import EmulatedLines, I2CBus
from harness.sim import Start
from harness.tof import registers as R
from harness.tof.layout import load_layout
from harness.tof.model import Obstacle, Scene, TofModelConfig, range_many, range_once, roi_fan, sensor_basis
from harness.tof.ring import TofRing
from harness.tof.vl53l1x import VL53L1X, Ranging, RangingSetup
from harness.world import World, WorldConfig
from learner.onboard.drivers.vl53l1x import TofRingDriver

SCENE = Scene(CageConfig(), TofModelConfig(obstacles=(Obstacle((0.2, 0.2, 0.0), (0.6, 0.5, 1.1), 0.4),)))
SETUPS = [RangingSetup("long", 0.05, 60.0, 0.25), RangingSetup("short", 0.02, 15.0, 1.0, (4, 8)),
          RangingSetup("medium", 0.1, 90.0, 0.0, (8, 8))]  # fmt: skip


def random_rows(seed: int, n: int):
    """n origins around the cage (some beyond a wall, in the obstacle or touching it) with fans of their own."""
    rng = np.random.default_rng(seed)
    origins = rng.uniform((-1.7, -1.7, -0.1), (1.7, 1.7, 2.5), (n, 3))
    origins[: n // 4] = (0.4, 0.35, 1.1)  # on the obstacle's top, touching it, or in it
    origins[: n // 4, 2] += rng.uniform(-0.01, 0.02, n // 4)
    setups = [SETUPS[k] for k in rng.integers(0, len(SETUPS), n)]
    axes = rng.standard_normal((n, 3))
    dirs = np.stack([roi_fan(27.0, s.roi) @ sensor_basis(a) for s, a in zip(setups, axes, strict=True)])
    return origins, dirs, setups, rng.normal(0.0, 5.0, n).tolist()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30))
def test_a_batch_of_rangings_gives_each_one_what_it_gives_alone(seed, n):
    origins, dirs, setups, offsets = random_rows(seed, n)
    together = [np.random.default_rng([seed, i]) for i in range(n)]
    alone = [np.random.default_rng([seed, i]) for i in range(n)]
    got = range_many(SCENE, origins, dirs, setups, offsets, together)
    want = [range_once(SCENE, origins[i], dirs[i], setups[i], offsets[i], alone[i]) for i in range(n)]
    assert got == want
    assert [g.standard_normal() for g in together] == [g.standard_normal() for g in alone]  # as many draws each


def rig(seed: int, at_once: bool) -> tuple[I2CBus, TofRing, TofRingDriver]:
    bus = I2CBus()
    lines = EmulatedLines(bus, 24)
    ring = TofRing(bus, lines, seed=seed)
    if at_once:
        for part in ring.sensors:
            part._later = None  # every ranging's optics at its end, as without the ring's batches
    return bus, ring, TofRingDriver(bus, lines, load_layout(), sleep=bus.sleep)


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 2**16))
@example(seed=6227)  # polls that find every other one empty
def test_a_ring_that_works_out_its_rangings_later_reads_as_one_that_measures_at_once(seed):
    rng = np.random.default_rng(seed)
    rigs = [rig(seed, at_once) for at_once in (False, True)]
    for _, _, driver in rigs:
        driver.boot()
        driver.start()
    t0 = rigs[0][0].now_s
    assert rigs[1][0].now_s == t0
    fresh = 0
    for step in range(12):
        position = tuple(rng.uniform((-1.0, -1.0, 0.2), (1.0, 1.0, 2.0)).tolist())
        q = rng.standard_normal(4) * (0.1, 0.05, 0.05, 0.3) + (1.0, 0.0, 0.0, 0.0)
        quaternion = tuple((q / np.linalg.norm(q)).tolist())
        # poses a millisecond apart, the polls at irregular times, so rangings end before and during them
        t = t0 + 0.072 * step + rng.uniform(0.0, 0.03)
        readouts = []
        for bus, ring, driver in rigs:
            for k in range(30):
                ring.set_pose(position, quaternion)
                bus.advance_to(t + 0.001 * k)
            readouts.append(driver.poll())
        a, b = readouts
        assert np.array_equal(a.ranges_m, b.ranges_m, equal_nan=True) and np.array_equal(a.status, b.status)
        assert np.array_equal(a.fresh, b.fresh)
        fresh += a.fresh.sum()
    # Not a ring that says nothing. The polls fall 42 to 102 ms apart, any two intervals in a row over 114 ms,
    # longer than a 72 ms ranging period: so each sensor reads fresh at least once in every two of the 11
    # intervals. That is 5 fresh readings per sensor at least (seed 6227 gives 6; 150 failed there).
    assert fresh >= 5 * 24
    for part in range(24):  # every register the host can read, results included
        images = [driver.sensors[part].read(0x0000, 0x0200) for _, _, driver in rigs]
        assert images[0] == images[1]


@settings(max_examples=60, deadline=None)
@given(writes=st.lists(st.tuples(st.integers(0x0000, 0x00E0), st.binary(min_size=1, max_size=6)), max_size=40))
def test_a_part_ranges_with_the_configuration_its_registers_hold_after_any_writes(writes):
    part = VL53L1X(measure=lambda setup: Ranging(100.0, R.RANGECOMPLETE, 5.0, 1.0, 0.2, 20.0))
    part.set_xshut(True, 0.0)
    t = 0.002
    for index, data in writes:
        part.i2c_write(index.to_bytes(2, "big") + data, t)
        part.i2c_write(bytes([0x00, R.SYSTEM__MODE_START, R.MODE_BACK_TO_BACK]), t)
        t += 0.3
        part.advance(t)
        # what a ranging started now latches: never a configuration from before a write
        assert part._setup is None or part._setup == part._read_setup()


@settings(max_examples=40, deadline=None)
@given(ops=st.lists(st.tuples(st.sampled_from(["xshut", "move", "reset", "read"]), st.integers(0, 3),
                              st.integers(0x08, 0x77)), max_size=30))  # fmt: skip
def test_the_bus_finds_every_part_at_its_address_as_the_addresses_change(ops):
    bus = I2CBus()
    lines = EmulatedLines(bus, 4, initial=False)
    parts = [VL53L1X(measure=lambda setup: Ranging(100.0, R.RANGECOMPLETE, 5.0, 1.0, 0.2, 20.0)) for _ in range(4)]
    for i, part in enumerate(parts):
        bus.attach(part)
        lines.connect(i, part.set_xshut)
    for op, i, address in ops:
        at = parts[i].address
        with contextlib.suppress(OSError):  # a part that is off NACKs
            if op == "xshut":
                lines.write(i, not lines.read(i))
            elif op == "move" and at is not None:
                bus.write_i2c_block_data(at, 0x00, [R.I2C_SLAVE__DEVICE_ADDRESS, address])
            elif op == "reset" and at is not None:
                bus.write_i2c_block_data(at, 0x00, [R.SOFT_RESET, 0x00])
                bus.write_i2c_block_data(at, 0x00, [R.SOFT_RESET, 0x01])
            else:
                bus.write_quick(address)
        for addr in range(0x80):
            answering = [p for p in parts if p.address == addr]
            try:
                bus.write_quick(addr)
                assert answering
            except OSError:
                assert not answering


def test_a_world_that_asks_for_the_pose_only_when_the_ring_needs_it_ranges_as_one_that_reads_it_every_step():
    # A tumbling fall, stepped by run_until and by single steps in turns, the ring polled between any two steps.
    start = Start(position_m=(0.2, -0.1, 1.6), velocity_mps=(0.4, 0.2, 1.0), body_rates_rps=(1.5, 0.8, 2.0))
    worlds = [World(WorldConfig(), start, seed=2) for _ in range(2)]
    eager = worlds[1].ring
    eager.advance = lambda t_s, pose: eager.update(pose())  # the pose read at every update, as before
    drivers = [TofRingDriver(w.bus, w.lines, w.ring.layout, sleep=w.bus.sleep) for w in worlds]
    for driver in drivers:
        driver.boot()
        driver.start()
    rng = np.random.default_rng(4)
    ranges = []
    while worlds[0].time_s < 0.8:
        steps, single = int(rng.integers(1, 40)), bool(rng.integers(0, 2))
        readouts = []
        for world, driver in zip(worlds, drivers, strict=True):
            if single:
                for _ in range(steps):
                    world.step()
            else:
                world.run_until(world.time_s + steps * world.sim.config.dt_s)
            readouts.append(driver.poll())
        a, b = readouts
        assert np.array_equal(a.ranges_m, b.ranges_m, equal_nan=True) and np.array_equal(a.fresh, b.fresh)
        ranges.append(a.ranges_m)
    assert len({tuple(np.round(r, 3)) for r in ranges}) > 10  # the ranges moved with the fall
