"""Cost of the emulated onboard sensors per 72 ms agent step (the paper's control period).

One step: 144 physics steps at 2 kHz; after each, the ToF ring gets the new pose (its 24 sensors range
from it as their 50 ms budgets end) and the mocap stream captures and sends its 120 Hz frames over real UDP
on loopback; at the step's end a driver reads all 24 sensors over the emulated I2C bus (data ready, the
17-byte result, interrupt clear), as onboard code would.

Prints, medians of repeats measured in this run:
    sensors_ms_per_step      ToF updates + bus reads + mocap, per step (what this issue adds)
    sim_ms_per_step          the physics alone for the same step (baseline)
    raycast_ms_per_step      24 rangings' optics alone, no registers or bus (baseline)
    bus_busy_ms_per_step     I2C wire time the reads took at 400 kHz (must fit in 72 ms on the drone)

    python benchmarks/bench_sensors.py [--steps 40] [--repeats 5]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import time

import numpy as np
from smbus2 import i2c_msg

from harness.i2c import EmulatedLines, I2CBus
from harness.mocap import MocapStream, UdpSender
from harness.sim import Sim, Start, trim_hover_command
from harness.tof import TofRing
from harness.tof.model import range_once
from harness.tof.vl53l1x import RangingSetup

STEP_S = 0.072


def write(bus: I2CBus, addr: int, index: int, data: bytes) -> None:
    bus.i2c_rdwr(i2c_msg.write(addr, bytes([index >> 8, index & 0xFF]) + data))


def read(bus: I2CBus, addr: int, index: int, n: int) -> bytes:
    w, r = i2c_msg.write(addr, [index >> 8, index & 0xFF]), i2c_msg.read(addr, n)
    bus.i2c_rdwr(w, r)
    return bytes(r)


def bring_up(bus: I2CBus, lines: EmulatedLines) -> list[int]:
    """XSHUT boot to addresses 0x30.., then long mode (the power-on default), 50 ms budget, 72 ms period."""
    for line in range(24):
        lines.write(line, False)
    addrs = []
    for line in range(24):
        lines.write(line, True)
        while not read(bus, 0x29, 0x00E5, 1)[0] & 1:
            bus.sleep(0.0002)
        write(bus, 0x29, 0x0001, bytes([0x30 + line]))
        addrs.append(0x30 + line)
    for a in addrs:
        write(bus, a, 0x005E, (0x00AD).to_bytes(2, "big"))  # RANGE_CONFIG__TIMEOUT_MACROP_A_HI: 50 ms, long
        write(bus, a, 0x0061, (0x00C6).to_bytes(2, "big"))
        cal = int.from_bytes(read(bus, a, 0x00DE, 2), "big") & 0x3FF
        write(bus, a, 0x006C, int(cal * 72 * 1.075).to_bytes(4, "big"))
        write(bus, a, 0x0087, b"\x40")
    return addrs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=40, help="72 ms steps per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    sim = Sim()
    cmd = trim_hover_command(sim)
    u = (cmd,) * 4
    n_phys = round(STEP_S / sim.config.dt_s)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    sensors_ms, sim_ms, ray_ms, busy_ms, valid = [], [], [], [], []
    for rep in range(args.repeats):
        bus = I2CBus()
        lines = EmulatedLines(bus, 24)
        ring = TofRing(bus, lines, seed=rep)
        sender = UdpSender(*sink.getsockname())
        mocap = MocapStream(sender)
        addrs = bring_up(bus, lines)
        sim.reset(Start(position_m=(0.1, -0.2, 1.0), rotor_speed_rad_s=sim.hover_rotor_speed()))
        t_clock = bus.now_s  # the bus clock runs ahead of sim time by the bring-up
        t_sim = t_sensors = 0.0
        busy0, reads_ok = bus.busy_s, 0
        for _ in range(args.steps):
            for _ in range(n_phys):
                t0 = time.perf_counter()
                sim.step(u)
                s = sim.state()
                t1 = time.perf_counter()
                ring.update(s._replace(t_s=t_clock + s.t_s))
                mocap.update(s)
                t_sensors += time.perf_counter() - t1
                t_sim += t1 - t0
            t1 = time.perf_counter()
            for a in addrs:
                if read(bus, a, 0x0031, 1)[0] & 1:  # power-on polarity is active low: bit0 == 0 is ready
                    continue
                result = read(bus, a, 0x0089, 17)
                reads_ok += (result[0] & 0x1F) in (9, 19)
                write(bus, a, 0x0086, b"\x01")
            t_sensors += time.perf_counter() - t1
            try:
                while sink.recv(4096):
                    pass
            except BlockingIOError:
                pass
        sender.close()
        sensors_ms.append(t_sensors / args.steps * 1000)
        sim_ms.append(t_sim / args.steps * 1000)
        busy_ms.append((bus.busy_s - busy0) / args.steps * 1000)
        valid.append(reads_ok / args.steps)
        setup = RangingSetup("long", 0.05, 90.0, 1.0)
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            for i in range(24):
                range_once(ring.scene, *ring.rays(i), setup, 0.0, rng)
        ray_ms.append((time.perf_counter() - t0) / args.steps * 1000)
    sink.close()
    print(f"sensors_ms_per_step {statistics.median(sensors_ms):.3f}")
    print(f"sim_ms_per_step {statistics.median(sim_ms):.3f}")
    print(f"raycast_ms_per_step {statistics.median(ray_ms):.3f}")
    print(f"bus_busy_ms_per_step {statistics.median(busy_ms):.3f}")
    print(f"valid_readings_per_step {statistics.median(valid):.1f} of 24")


if __name__ == "__main__":
    main()
