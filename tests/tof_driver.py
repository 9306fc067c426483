"""A small ULD-style VL53L1X driver, written for these tests against the smbus2 API only.

It follows the sequence ST's Ultra Lite Driver documents (boot state, sensor id, the 91-byte default
configuration, one ranging for VHV, distance mode, timing budget, inter-measurement period, data ready by
interrupt polarity, the 17-byte result read, interrupt clear), so the emulation is proved by what a driver
for the real part does. Register writes are one burst each; reads are a combined write-then-read
(`combined=True`) or two separate transactions.
"""

from __future__ import annotations

from smbus2 import i2c_msg

# ST's ULD default configuration, registers 0x2D..0x87 (a driver-side table, sent as one burst).
DEFAULT_CONFIGURATION = bytes.fromhex(
    "00 00 00 01 02 00 02 08 00 08 10 01 01 00 00 00 00 ff 00 0f 00 00 00 00 00 20 0b 00 00 02 0a 21"
    "00 00 05 00 00 00 00 c8 00 00 38 ff 01 00 08 00 00 01 cc 0f 01 f1 0d 01 68 00 80 08 b8 00 00 00"
    "00 0f 89 00 00 00 00 00 00 00 01 0f 0d 0e 0e 00 00 02 c7 ff 9b 00 00 00 01 00 00"
)
assert len(DEFAULT_CONFIGURATION) == 91

TIMING_WORDS = {  # (distance mode, budget ms) -> RANGE_CONFIG__TIMEOUT_MACROP_A_HI, _B_HI
    (1, 15): (0x001D, 0x0027), (1, 20): (0x0051, 0x006E), (1, 33): (0x00D6, 0x006E), (1, 50): (0x01AE, 0x01E8),
    (1, 100): (0x02E1, 0x0388), (1, 200): (0x03E1, 0x0496), (1, 500): (0x0591, 0x05C1),
    (2, 20): (0x001E, 0x0022), (2, 33): (0x0060, 0x006E), (2, 50): (0x00AD, 0x00C6), (2, 100): (0x01CC, 0x01EA),
    (2, 200): (0x02D9, 0x02F8), (2, 500): (0x048F, 0x04A4),
}  # fmt: skip
ULD_STATUS = {9: 0, 6: 1, 4: 2, 8: 3, 5: 4, 3: 5, 19: 6, 7: 7, 12: 9, 18: 10, 22: 11, 23: 12, 13: 13}


class UldStyleDriver:
    def __init__(self, bus, address: int = 0x29, combined: bool = True) -> None:
        self.bus = bus
        self.address = address
        self.combined = combined

    # -- register access ----------------------------------------------------------------------------
    def write(self, index: int, data: bytes) -> None:
        self.bus.i2c_rdwr(i2c_msg.write(self.address, bytes([index >> 8, index & 0xFF]) + bytes(data)))

    def read(self, index: int, n: int) -> bytes:
        w = i2c_msg.write(self.address, [index >> 8, index & 0xFF])
        r = i2c_msg.read(self.address, n)
        if self.combined:
            self.bus.i2c_rdwr(w, r)
        else:
            self.bus.i2c_rdwr(w)
            self.bus.i2c_rdwr(r)
        return bytes(r)

    def rd8(self, index: int) -> int:
        return self.read(index, 1)[0]

    def rd16(self, index: int) -> int:
        return int.from_bytes(self.read(index, 2), "big")

    def wr8(self, index: int, value: int) -> None:
        self.write(index, bytes([value]))

    def wr16(self, index: int, value: int) -> None:
        self.write(index, value.to_bytes(2, "big"))

    def wr32(self, index: int, value: int) -> None:
        self.write(index, value.to_bytes(4, "big"))

    # -- the ULD's functions ------------------------------------------------------------------------
    def boot_state(self) -> int:
        return self.rd8(0x00E5) & 0x01

    def sensor_id(self) -> int:
        return self.rd16(0x010F)

    def set_i2c_address(self, new_address_8bit: int) -> None:
        self.wr8(0x0001, new_address_8bit >> 1)
        self.address = new_address_8bit >> 1

    def interrupt_polarity(self) -> int:
        return 0 if self.rd8(0x0030) & 0x10 else 1

    def data_ready(self) -> bool:
        return (self.rd8(0x0031) & 0x01) == self.interrupt_polarity()

    def start_ranging(self) -> None:
        self.wr8(0x0087, 0x40)

    def stop_ranging(self) -> None:
        self.wr8(0x0087, 0x00)

    def clear_interrupt(self) -> None:
        self.wr8(0x0086, 0x01)

    def wait_data_ready(self, poll_s: float = 0.0005, timeout_s: float = 2.0) -> float:
        """Poll until data ready; returns the bus time it was seen (the bus clock is the wait)."""
        t0 = self.bus.now_s
        while not self.data_ready():
            if self.bus.now_s - t0 > timeout_s:
                raise TimeoutError("no data ready")
            self.bus.sleep(poll_s)
        return self.bus.now_s

    def sensor_init(self) -> None:
        self.write(0x002D, DEFAULT_CONFIGURATION)
        self.start_ranging()
        self.wait_data_ready()
        self.clear_interrupt()
        self.stop_ranging()
        self.wr8(0x0008, 0x09)
        self.wr8(0x000B, 0x00)

    def set_distance_mode(self, mode: int) -> None:
        budget = self.timing_budget_ms()
        short = mode == 1
        self.wr8(0x004B, 0x14 if short else 0x0A)
        self.wr8(0x0060, 0x07 if short else 0x0F)
        self.wr8(0x0063, 0x05 if short else 0x0D)
        self.wr8(0x0069, 0x38 if short else 0xB8)
        self.wr16(0x0078, 0x0705 if short else 0x0F0D)
        self.wr16(0x007A, 0x0606 if short else 0x0E0E)
        if budget:
            self.set_timing_budget_ms(budget)

    def distance_mode(self) -> int:
        return {0x14: 1, 0x0A: 2}.get(self.rd8(0x004B), 0)

    def set_timing_budget_ms(self, ms: int) -> None:
        a, b = TIMING_WORDS[(self.distance_mode(), ms)]
        self.wr16(0x005E, a)
        self.wr16(0x0061, b)

    def timing_budget_ms(self) -> int:
        a = self.rd16(0x005E)
        for (mode, ms), (wa, _) in TIMING_WORDS.items():
            if wa == a and mode == self.distance_mode():
                return ms
        return 0

    def set_inter_measurement_ms(self, ms: int) -> None:
        clock_pll = self.rd16(0x00DE) & 0x3FF
        self.wr32(0x006C, int(clock_pll * ms * 1.075))

    def result(self) -> dict[str, int]:
        t = self.read(0x0089, 17)
        return {
            "status": ULD_STATUS.get(t[0] & 0x1F, 255),
            "ambient": (t[7] << 8 | t[8]) * 8,
            "spads": t[3],
            "signal_per_spad": (t[15] << 8 | t[16]) * 8,
            "distance_mm": t[13] << 8 | t[14],
        }
