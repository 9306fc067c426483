"""The emulated I2C bus (smbus2's SMBus API) and the GPIO lines beside it."""

from harness.i2c.bus import I2CBus, I2CBusConfig, I2CDevice
from harness.i2c.gpio import EmulatedLines

__all__ = ["EmulatedLines", "I2CBus", "I2CBusConfig", "I2CDevice"]
