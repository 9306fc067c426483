"""The emulated bus: smbus2 calls become the bytes Linux puts on the wire, NACKs, bus time, XSHUT lines."""

from __future__ import annotations

import errno
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st
from smbus2 import i2c_msg

from harness.i2c import EmulatedLines, I2CBus, I2CBusConfig
from harness.tof import VL53L1X
from learner.onboard.gpio import OutputLines


class Recorder:
    """A bare device that logs every message it gets and answers reads from a fixed byte stream."""

    def __init__(self, address: int, stream: bytes = b"") -> None:
        self.address = address
        self.next_event_s = float("inf")
        self.log: list[tuple[str, bytes]] = []
        self._stream = stream

    def advance(self, t_s: float) -> None:
        pass

    def i2c_write(self, data: bytes, t_s: float) -> None:
        self.log.append(("w", data))

    def i2c_read(self, n: int, t_s: float) -> bytes:
        data, self._stream = self._stream[:n], self._stream[n:]
        self.log.append(("r", data))
        return data


def booted_vl53l1x(bus: I2CBus) -> VL53L1X:
    dev = VL53L1X(measure=lambda setup: None)
    bus.attach(dev)
    dev.set_xshut(True, bus.now_s)
    bus.sleep(0.002)
    return dev


@pytest.mark.parametrize(
    "call",
    [
        lambda b: b.write_quick(0x42),
        lambda b: b.read_byte(0x42),
        lambda b: b.read_byte_data(0x42, 0),
        lambda b: b.write_i2c_block_data(0x42, 0, [1, 2]),
        lambda b: b.i2c_rdwr(i2c_msg.write(0x42, [0, 0]), i2c_msg.read(0x42, 2)),
    ],
)
def test_absent_address_nacks_with_the_errno_linux_gives(call):
    bus = I2CBus()
    bus.attach(Recorder(0x29))
    with pytest.raises(OSError) as e:
        call(bus)
    assert e.value.errno == errno.EREMOTEIO  # 121, the Raspberry Pi's i2c-bcm2835 on a missing ACK


def test_smbus_calls_put_the_kernels_bytes_on_the_wire():
    dev = Recorder(0x10, stream=bytes([0x34, 0x12, 0xAB, 3, 7, 8, 9, 0xEE]))
    bus = I2CBus()
    bus.attach(dev)
    assert bus.read_word_data(0x10, 0x05) == 0x1234  # SMBus words travel low byte first
    bus.write_word_data(0x10, 0x06, 0xBEEF)
    assert bus.read_byte_data(0x10, 0x07) == 0xAB
    assert bus.read_block_data(0x10, 0x08) == [7, 8, 9]  # the first byte read is the count
    bus.write_block_data(0x10, 0x09, [1, 2])
    bus.write_quick(0x10)
    assert dev.log == [
        ("w", b"\x05"), ("r", b"\x34\x12"),
        ("w", b"\x06\xef\xbe"),
        ("w", b"\x07"), ("r", b"\xab"),
        ("w", b"\x08"), ("r", b"\x03"), ("r", b"\x07\x08\x09"),
        ("w", b"\x09\x02\x01\x02"),
        ("w", b""),
    ]  # fmt: skip


def test_combined_and_separate_reads_of_a_16_bit_index_agree():
    bus = I2CBus()
    booted_vl53l1x(bus)
    w, r = i2c_msg.write(0x29, [0x01, 0x0F]), i2c_msg.read(0x29, 3)
    bus.i2c_rdwr(w, r)
    assert list(r) == [0xEA, 0xCC, 0x10]
    bus.i2c_rdwr(i2c_msg.write(0x29, [0x01, 0x0F]))
    r2 = i2c_msg.read(0x29, 3)
    bus.i2c_rdwr(r2)
    assert bytes(r2) == bytes(r)
    # An SMBus-only driver sets the index with "write byte data" (hi, lo) and reads on from it.
    bus.write_byte_data(0x29, 0x01, 0x0F)
    assert [bus.read_byte(0x29) for _ in range(3)] == [0xEA, 0xCC, 0x10]  # the index auto-increments


@given(n_write=st.integers(0, 40), n_read=st.integers(1, 40), overhead_us=st.sampled_from([0.0, 60.0]))
def test_bus_time_is_the_wire_time_at_400_khz(n_write, n_read, overhead_us):
    bus = I2CBus(I2CBusConfig(transaction_overhead_s=overhead_us * 1e-6))
    bus.attach(Recorder(0x10, stream=bytes(n_read)))
    t0 = bus.now_s
    bus.i2c_rdwr(i2c_msg.write(0x10, bytes(n_write)), i2c_msg.read(0x10, n_read))
    # START + address (10 clocks) per message, 9 clocks a byte, one STOP
    bits = (10 + 9 * n_write) + (10 + 9 * n_read) + 1
    assert bus.busy_s == pytest.approx(bits / 400e3, rel=1e-12)
    assert bus.now_s - t0 == pytest.approx(bits / 400e3 + overhead_us * 1e-6, rel=1e-12)


def test_a_result_read_of_24_sensors_fits_a_72_ms_step_on_the_wire():
    # The fact onboard code needs: 24 x (poll data ready, 17-byte result, clear) at 400 kHz.
    per_sensor_bits = (10 + 18 + 10 + 9 + 1) + (10 + 18 + 10 + 153 + 1) + (10 + 27 + 1)
    bus = I2CBus()
    bus.attach(Recorder(0x10, stream=bytes(24 * 18)))
    for _ in range(24):
        bus.i2c_rdwr(i2c_msg.write(0x10, [0, 0x31]), i2c_msg.read(0x10, 1))
        bus.i2c_rdwr(i2c_msg.write(0x10, [0, 0x89]), i2c_msg.read(0x10, 17))
        bus.i2c_rdwr(i2c_msg.write(0x10, [0, 0x86, 1]))
    assert bus.busy_s == pytest.approx(24 * per_sensor_bits / 400e3)
    assert bus.busy_s < 0.072


def test_two_devices_on_one_address_both_take_writes_and_reads_are_wired_and():
    a, b = Recorder(0x29, stream=b"\xf0"), Recorder(0x29, stream=b"\x3c")
    bus = I2CBus()
    bus.attach(a)
    bus.attach(b)
    assert bus.read_byte(0x29) == 0x30
    bus.write_byte(0x29, 7)
    assert a.log[-1] == b.log[-1] == ("w", b"\x07")


def test_lines_reject_unknown_line_and_tell_listeners_with_bus_time():
    bus = I2CBus()
    lines = EmulatedLines(bus, 2, initial=False)
    seen = []
    lines.connect(1, lambda high, t: seen.append((high, t)))
    bus.sleep(0.5)
    lines.write(1, True)
    assert seen == [(False, 0.0), (True, 0.5)]
    with pytest.raises(ValueError):
        lines.write(2, True)
    assert isinstance(lines, OutputLines)  # the onboard code's interface, which a real GPIO wrapper also meets


def test_a_realtime_bus_clock_never_runs_behind_the_wall_clock():
    bus = I2CBus(I2CBusConfig(realtime=True))
    time.sleep(0.02)
    assert bus.now_s >= 0.02  # a driver that sleeps instead of polling still sees time pass
    assert I2CBus().now_s == 0.0
