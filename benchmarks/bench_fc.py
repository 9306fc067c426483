"""Real-time factor of sim + emulated FC (2 kHz PID, IMU read over the SPI register path), against the bare sim.

Both fly the same hover in one process on one core: the FC armed in angle mode at centre stick with an MSP
SET_RAW_RC frame every 20 ms through the in-process 115200-baud pipe, the bare sim at its
trimmed hover command. Their repeats alternate, so that both see the same load on a shared machine.
Prints medians of the repeats, one figure per line, and the median of the per-repeat ratio FC / bare sim.

The FC's 2 kHz hot path and the IMU's sampling are compiled (harness/fc/_loop.c, harness/imu/_sample.c).
"""

from __future__ import annotations

import statistics
import struct
import time
from collections.abc import Callable

from harness.fc.board import Board
from harness.fc.transport import LinkPipe
from harness.sim import Sim, SimConfig, Start, trim_hover_command
from learner.onboard.msp import MspFrame, encode
from learner.onboard.msp.commands import MSP_SET_RAW_RC

REPEATS = 9
STEPS = 4000  # 2 s simulated per repeat
FRAME_EVERY = 40  # 20 ms: 3.5 serves one MSP command per 10 ms, so this leaves room for requests


def rc_frame(aux1: int) -> bytes:
    return encode(MspFrame(MSP_SET_RAW_RC, struct.pack("<8H", 1500, 1500, 1500, 1500, aux1, 1500, 1500, 1500)))


def fc_flight() -> Callable[[], float]:
    """Boot, calibrate, arm and take off; returns a function that flies STEPS more and returns the seconds taken."""
    sim = Sim(SimConfig(dt_s=0.0005))
    sim.reset(Start())
    board = Board(sim)
    pipe = LinkPipe(lambda: board.time_s)
    board.fc.port = pipe.fc_port
    idle = encode(MspFrame(MSP_SET_RAW_RC, struct.pack("<8H", 1500, 1500, 1000, 1500, 1000, 1500, 1500, 1500)))
    for k in range(12_000):  # 6 s on the floor: calibration and the boot grace time pass
        if k % FRAME_EVERY == 0:
            pipe.write(idle)
        board.step()
    arm = encode(MspFrame(MSP_SET_RAW_RC, struct.pack("<8H", 1500, 1500, 1000, 1500, 1900, 1500, 1500, 1500)))
    for k in range(1000):
        if k % FRAME_EVERY == 0:
            pipe.write(arm)
        board.step()
    if not board.fc.armed:
        raise RuntimeError("the FC did not arm; the benchmark would not measure flight")
    frame = rc_frame(1900)
    for k in range(2000):  # take off
        if k % FRAME_EVERY == 0:
            pipe.write(frame)
        board.step()

    def fly() -> float:
        t0 = time.perf_counter()
        for k in range(STEPS):
            if k % FRAME_EVERY == 0:
                pipe.write(frame)
            board.step()
            pipe.read()
        return time.perf_counter() - t0

    return fly


def sim_flight() -> Callable[[], float]:
    """The bare sim hovering at its trimmed command; returns a function that flies STEPS and times them."""
    sim = Sim(SimConfig(dt_s=0.0005))
    u = (trim_hover_command(sim),) * 4
    sim.reset(Start(position_m=(0.0, 0.0, 1.0), rotor_speed_rad_s=sim.hover_rotor_speed()))

    def fly() -> float:
        t0 = time.perf_counter()
        for _ in range(STEPS):
            sim.step(u)
        return time.perf_counter() - t0

    return fly


def bench_fc(repeats: int = REPEATS) -> tuple[float, float, float]:
    """(FC real-time factor, bare sim real-time factor, median per-repeat ratio of the two)."""
    fc, bare = fc_flight(), sim_flight()
    fc_s, sim_s = [], []
    for _ in range(repeats):
        fc_s.append(fc())
        sim_s.append(bare())
    simulated = STEPS * 0.0005
    ratios = [s / f for f, s in zip(fc_s, sim_s, strict=True)]
    return simulated / statistics.median(fc_s), simulated / statistics.median(sim_s), statistics.median(ratios)


if __name__ == "__main__":
    fc, bare, ratio = bench_fc()
    print(f"fc_realtime_factor {fc:.1f}")
    print(f"sim_realtime_factor {bare:.1f}")
    print(f"fc_over_sim_ratio {ratio:.2f}")
