"""One flight in lockstep: the world, the onboard loop on the world's emulated endpoints, and a controller.

The onboard side is built exactly as on the drone (learner.onboard.devices, by default with every endpoint
"emulated", the learner's own loop and drivers); only the clock and the endpoint objects come from the harness.
It is set up in one pass: the controller from the config, then the devices, then the loop around both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from harness.airframe import Overrides, load_airframe, mass_properties
from harness.faults import FaultSpec, Injector
from harness.sim import Start
from harness.tof.model import mode_range_m, reach_m
from harness.world import LockstepClock, World, WorldConfig
from learner.onboard.devices import DeviceConfig, layout_path, open_devices
from learner.onboard.loop import HOVER_HEIGHT_M, FlightError, Goal, LoopConfig, OnboardLoop, StepRecord
from learner.onboard.slot import TrimConfig, make_controller
from learner.onboard.streams import StepWindow
from learner.onboard.tof_layout import read_layout


@dataclass
class Flight:
    world: World
    loop: OnboardLoop
    records: list[StepRecord]
    fc_identity: str


def random_floor_start(rng: np.random.Generator, yaw_enabled: bool, margin_m: float = 0.5) -> Start:
    """Standing on the floor somewhere in the cage; facing a cardinal direction unless yaw is enabled."""
    half = 1.5 - margin_m
    yaw = rng.uniform(-math.pi, math.pi) if yaw_enabled else rng.integers(0, 4) * math.pi / 2
    return Start(position_m=(rng.uniform(-half, half), rng.uniform(-half, half), None), rpy_rad=(0.0, 0.0, yaw))


def room_trim(trim: TrimConfig, world: WorldConfig, ranging: tuple[str, int] | None = None) -> TrimConfig:
    """The goal trim told the walls, the foil band and the ToF cone that this world has, as a user tells the
    real drone's in [loop.trim.room]: its ToF position is measured against those walls. With the onboard ToF
    driver's `ranging` (distance mode, timing budget in ms), also how far this world's surfaces return light."""
    cage, optics = world.sim.cage, world.tof
    low, high = zip(*cage.bounds, strict=True)
    room = replace(trim.room, low_m=low, high_m=high, foil_top_m=cage.foil_top_m, fov_deg=optics.fov_deg)
    if ranging is not None:
        square = mode_range_m(optics, ranging[0], ranging[1] / 1000)
        s = optics.surfaces
        surfaces = {"foil": s.foil, "netting": s.wall, "floor": s.floor, "ceiling": s.ceiling}
        room = replace(room, **{f"{name}_reach_m": float(reach_m(square, rho)) for name, rho in surfaces.items()})
    return replace(trim, room=room)


def marker_follows(goal_at: Callable[[float], np.ndarray], world: World) -> Callable[[float], np.ndarray]:
    """goal_at, moving the world's marker under each new goal as the person who sets the goals would."""
    shown: list[np.ndarray] = []

    def at(t_s: float) -> np.ndarray:
        goal = np.asarray(goal_at(t_s))
        if not shown or not np.array_equal(goal, shown[0]):
            world.set_marker((goal[0], goal[1], goal[2] - HOVER_HEIGHT_M), goal[3:7])
            shown[:] = [goal]
        return goal

    at(0.0)
    return at


def fly(
    controller: str,
    loop_config: LoopConfig,
    start: Start,
    goal: Goal,
    seconds: float,
    seed: int,
    world_config: WorldConfig | None = None,
    land: bool = True,
    on_step: Callable[[StepRecord, StepWindow], bool | None] | None = None,
    marker: tuple[float, float, float] | None = None,
    on_world: Callable[[World], None] | None = None,
    overrides: Overrides | None = None,
    faults: Sequence[FaultSpec] = (),
    failsafe_s: float = 0.0,
    devices: DeviceConfig | None = None,
    sample: bool = False,
    on_loop: Callable[[OnboardLoop], None] | None = None,
    fc_board: Callable | None = None,
) -> Flight:
    """Boot, arm, fly `controller` for `seconds` towards `goal` (7,: the pose to hover at, or that pose by the
    seconds flown), then land under PID and disarm. The goal marker the mocap sees lies `marker`, by default
    HOVER_HEIGHT_M below the goal, and follows a goal that moves.
    `on_step` may return True to end the flight early; `on_world` is handed the world before the flight.
    `overrides` change the airframe for this flight; `faults` (harness/faults/) are seeded from `seed`. When
    the onboard loop gives up (a FlightError), the world runs on for `failsafe_s` so the FC's failsafe acts.
    `devices` (a device file, learner/onboard/devices.py) says which endpoints are real; by default every one
    is the world's emulation. `sample`: a learnt controller samples its actions, seeded by `seed`. `on_loop` is
    handed the onboard loop before it boots (a recording reads its streams and its controller's state).
    `fc_board`: the World's FC board factory (harness.fc_sitl.backend.sitl_factory: Betaflight's SITL)."""
    wc = world_config or WorldConfig()
    wc = replace(wc, tof_enabled=loop_config.uses_tof)
    injector = Injector(faults, seed)
    overrides = injector.overrides(overrides, mass_properties(load_airframe(wc.sim.airframe).components).mass_kg)
    world = World(wc, start, seed=seed, overrides=overrides, board=fc_board)
    if callable(goal):
        goal = marker_follows(goal, world)
    else:
        world.set_marker(marker or (goal[0], goal[1], goal[2] - HOVER_HEIGHT_M), goal[3:7])
    injector.install(world)
    if on_world is not None:
        on_world(world)
    tof = (devices or DeviceConfig()).tof if loop_config.uses_tof else None
    layout = read_layout(layout_path(tof.layout)) if tof is not None else None
    trim = room_trim(loop_config.trim, wc, (tof.distance_mode, tof.timing_budget_ms) if tof is not None else None)
    chosen = injector.wrap_controller(make_controller(controller, loop_config.limits, seed, trim, layout, sample))
    opened = open_devices(devices or DeviceConfig(), world.endpoints(), tof=loop_config.uses_tof)
    loop = OnboardLoop(opened, LockstepClock(world), loop_config, chosen)
    if on_loop is not None:
        on_loop(loop)
    try:
        identity, records = loop.mission(seconds, goal, on_step=on_step, land=land)
    except FlightError:
        world.run_until(world.time_s + failsafe_s)
        raise
    finally:
        opened.mocap.close()
        world.close()
    return Flight(world, loop, records, identity)
