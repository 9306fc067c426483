"""Real-time factor of sim + emulated FC (2 kHz PID, IMU read over the SPI register path), against the bare sim.

Both fly the same hover in one process on one core: the FC armed in angle mode at centre stick with an MSP
SET_RAW_RC frame every 20 ms through the in-process 115200-baud pipe, the bare sim at its
trimmed hover command. Prints medians of several repeats, one figure per line.
"""

from __future__ import annotations

import statistics
import struct
import time

from harness.fc.board import Board
from harness.fc.transport import LinkPipe
from harness.sim import Sim, SimConfig, Start, trim_hover_command
from learner.msp import MspFrame, encode
from learner.msp.commands import MSP_SET_RAW_RC

REPEATS = 5
STEPS = 4000  # 2 s simulated per repeat
FRAME_EVERY = 40  # 20 ms: 3.5 serves one MSP command per 10 ms, so this leaves room for requests


def rc_frame(aux1: int) -> bytes:
    return encode(MspFrame(MSP_SET_RAW_RC, struct.pack("<8H", 1500, 1500, 1500, 1500, aux1, 1500, 1500, 1500)))


def bench_fc() -> float:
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
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for k in range(STEPS):
            if k % FRAME_EVERY == 0:
                pipe.write(frame)
            board.step()
            pipe.read()
        times.append(time.perf_counter() - t0)
    return STEPS * 0.0005 / statistics.median(times)


def bench_sim() -> float:
    sim = Sim(SimConfig(dt_s=0.0005))
    u = (trim_hover_command(sim),) * 4
    sim.reset(Start(position_m=(0.0, 0.0, 1.0), rotor_speed_rad_s=sim.hover_rotor_speed()))
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(STEPS):
            sim.step(u)
        times.append(time.perf_counter() - t0)
    return STEPS * 0.0005 / statistics.median(times)


if __name__ == "__main__":
    fc = bench_fc()
    bare = bench_sim()
    print(f"fc_realtime_factor {fc:.1f}")
    print(f"sim_realtime_factor {bare:.1f}")
