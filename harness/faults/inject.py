"""Installing a flight's faults into a world: each family's wrapper around its device endpoint or hook."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from harness.airframe import Overrides
from harness.faults import airframe, mocap, serial, timing, tof
from harness.faults.base import FlightClock
from harness.faults.spec import FaultSpec
from harness.world import World


class Injector:
    """The faults of one flight, seeded. With no specs nothing is wrapped, so the flight is the fault-free one.

    Order of use (harness/flight.py): `overrides()` for the reset, `install(world)` before the onboard side
    opens its endpoints, `wrap_controller()` on the loop's controller (it starts the flight clock).
    """

    def __init__(self, specs: Sequence[FaultSpec], seed: int) -> None:
        self.specs = tuple(specs)
        self.seed = seed
        self.clock: FlightClock | None = None
        self._run_until = None

    def _kinds(self) -> set[str]:
        return {s.kind for s in self.specs}

    def overrides(self, base: Overrides | None, nominal_mass_kg: float) -> Overrides | None:
        if not self._kinds() & airframe.AT_START:
            return base
        return airframe.at_start_overrides(self.specs, base, nominal_mass_kg)

    def install(self, world: World) -> None:
        if not self.specs:
            return
        kinds = self._kinds()
        self.clock = clock = FlightClock(lambda: world.time_s)
        self._run_until = world.run_until
        if kinds & serial.KINDS and world.pipe is not None:
            # World.endpoints() hands the onboard side world.pipe: the wrapper goes in its place.
            world.pipe = serial.FaultyLink(world.pipe, clock, self.specs, self.seed)
        if kinds & tof.KINDS and world.ring is not None:
            world.bus = tof.FaultyBus(world.bus, world.ring, clock, self.specs, self.seed)
        if kinds & mocap.KINDS:
            mocap.MocapFaults(clock, self.specs, self.seed).install(world.mocap)
        if kinds & airframe.KINDS:
            world.before_step.append(airframe.AirframeFaults(world.sim, clock, self.specs, self.seed).step)

    def wrap_controller(self, controller: Any) -> Any:
        if self.clock is None:
            return controller
        return timing.FaultyController(controller, self.clock, self._run_until, self.specs, self.seed)
