"""The emulated I2C bus and SPI device refuse what Linux refuses, with the errno and exception the real stack gives.

Facts: drivers/i2c/i2c-dev.c (I2C_SLAVE takes 7-bit addresses without I2C_TENBIT; I2C_RDWR refuses 0 messages,
more than I2C_RDWR_IOCTL_MAX_MSGS = 42 and a message over 8192 bytes, all with EINVAL before anything is sent);
py-spidev's spidev_module.c (an empty xfer is a TypeError, one over the spidev bufsiz of 4096 bytes an
OverflowError, a mode above 3 a TypeError).
"""

from __future__ import annotations

import errno

import pytest
from hypothesis import given
from hypothesis import strategies as st
from smbus2 import i2c_msg

from harness.i2c import I2CBus
from harness.imu.icm20602 import WHO_AM_I, WHO_AM_I_ICM20602, Icm20602, SpiDev

SMBUS_CALLS = [
    lambda b, a: b.write_quick(a),
    lambda b, a: b.read_byte(a),
    lambda b, a: b.write_byte(a, 1),
    lambda b, a: b.read_byte_data(a, 0),
    lambda b, a: b.write_byte_data(a, 0, 1),
    lambda b, a: b.read_word_data(a, 0),
    lambda b, a: b.write_word_data(a, 0, 1),
    lambda b, a: b.process_call(a, 0, 1),
    lambda b, a: b.read_block_data(a, 0),
    lambda b, a: b.write_block_data(a, 0, [1]),
    lambda b, a: b.block_process_call(a, 0, [1]),
    lambda b, a: b.read_i2c_block_data(a, 0, 2),
    lambda b, a: b.write_i2c_block_data(a, 0, [1, 2]),
]


class Sink:
    """A device that answers every address and logs what reaches it."""

    next_event_s = float("inf")

    def __init__(self, address: int) -> None:
        self.address = address
        self.log: list[bytes] = []

    def advance(self, t_s: float) -> None:
        pass

    def i2c_write(self, data: bytes, t_s: float) -> None:
        self.log.append(data)

    def i2c_read(self, n: int, t_s: float) -> bytes:
        return bytes([1] * n)


@pytest.mark.parametrize("call", SMBUS_CALLS)
@given(address=st.integers(0x80, 0x3FF))
def test_smbus_calls_above_0x7f_get_einval_and_send_nothing(call, address):
    bus = I2CBus()
    dev = Sink(address)
    bus.attach(dev)
    with pytest.raises(OSError) as e:
        call(bus, address)
    assert e.value.errno == errno.EINVAL  # 22: i2c-dev's I2C_SLAVE ioctl, before the transfer
    assert bus.transactions == 0 and dev.log == []


@pytest.mark.parametrize("call", SMBUS_CALLS)
def test_smbus_calls_at_0x7f_reach_the_wire(call):
    bus = I2CBus()
    bus.attach(Sink(0x7F))
    call(bus, 0x7F)
    assert bus.transactions == 1


@given(n=st.one_of(st.just(0), st.integers(43, 200)))
def test_i2c_rdwr_of_0_or_over_42_messages_gets_einval(n):
    bus = I2CBus()
    dev = Sink(0x29)
    bus.attach(dev)
    with pytest.raises(OSError) as e:
        bus.i2c_rdwr(*[i2c_msg.write(0x29, [0, 1]) for _ in range(n)])
    assert e.value.errno == errno.EINVAL
    assert bus.transactions == 0 and dev.log == []


def test_i2c_rdwr_of_42_messages_goes_through():
    bus = I2CBus()
    dev = Sink(0x29)
    bus.attach(dev)
    bus.i2c_rdwr(*[i2c_msg.write(0x29, [0, k]) for k in range(42)])
    assert len(dev.log) == 42


@given(length=st.integers(8193, 20000), read=st.booleans(), position=st.integers(0, 2))
def test_a_message_over_8192_bytes_gets_einval_and_nothing_is_sent(length, read, position):
    bus = I2CBus()
    dev = Sink(0x29)
    bus.attach(dev)
    big = i2c_msg.read(0x29, length) if read else i2c_msg.write(0x29, bytes(length))
    msgs = [i2c_msg.write(0x29, [0, 1]) for _ in range(2)]
    msgs.insert(position, big)  # the kernel checks every message before the first goes out
    with pytest.raises(OSError) as e:
        bus.i2c_rdwr(*msgs)
    assert e.value.errno == errno.EINVAL
    assert bus.transactions == 0 and dev.log == []


def test_a_message_of_8192_bytes_goes_through():
    bus = I2CBus()
    dev = Sink(0x29)
    bus.attach(dev)
    bus.i2c_rdwr(i2c_msg.write(0x29, bytes(8192)))
    assert [len(d) for d in dev.log] == [8192]


def spi() -> SpiDev:
    dev = SpiDev({(0, 0): Icm20602()})
    dev.open(0, 0)
    dev.mode = 3
    return dev


@pytest.mark.parametrize("method", ["xfer", "xfer2"])
def test_an_empty_spi_transfer_is_a_type_error(method):
    with pytest.raises(TypeError, match="Empty argument list"):
        getattr(spi(), method)([])


@pytest.mark.parametrize("method", ["xfer", "xfer2"])
@given(n=st.integers(4097, 9000))
def test_an_spi_transfer_over_4096_bytes_is_an_overflow_error(method, n):
    with pytest.raises(OverflowError, match="exceeds 4096 bytes"):
        getattr(spi(), method)([WHO_AM_I | 0x80] + [0] * (n - 1))


def test_an_spi_transfer_of_4096_bytes_goes_through():
    rx = spi().xfer2([WHO_AM_I | 0x80] + [0] * 4095)
    assert len(rx) == 4096 and rx[1] == WHO_AM_I_ICM20602


@given(mode=st.integers(4, 255))
def test_an_spi_mode_above_3_is_a_type_error_and_keeps_the_mode(mode):
    dev = spi()
    with pytest.raises(TypeError, match="between 0 and 3"):
        dev.mode = mode
    assert dev.mode == 3
    assert dev.xfer2([WHO_AM_I | 0x80, 0])[1] == WHO_AM_I_ICM20602
