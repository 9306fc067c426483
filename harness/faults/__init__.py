"""Fault injection: the faults a real flight meets, scripted by start time, duration and severity.

A fault spec (harness/faults/spec.py, a scenario file's `[[faults]]` entry) names a kind from `KINDS`; the
`Injector` (inject.py) installs a flight's faults as wrappers around the device endpoints the onboard side
is handed and as a hook before each world step, so the device emulations themselves stay as they are:

  family    kinds                                                       where
  mocap     mocap_dropout, mocap_freeze, mocap_latency, mocap_jump      the relay's frames and datagrams
  lidar     tof_fail, tof_status_error, tof_stuck, tof_ambient,          the onboard side of the I2C bus
            i2c_nack, i2c_stall
  serial    serial_loss, serial_corrupt, serial_silent                  the onboard side of the FC's UART
  battery   battery_low (at start), battery_weak_cell                   Overrides; the battery's XML inputs
  airframe  motor_loss, payload (at start), wind_steady, wind_gust,     the motor/disturbance XML inputs
            wind_turbulence
  timing    loop_overrun, mocap_jitter                                  the loop's controller; the frames

Each module's docstring says what its faults do and with which model. Every fault draws from its own seeded
stream; a flight without faults installs nothing and flies bit for bit as it does without this package.
"""

from harness.faults.inject import Injector
from harness.faults.spec import KINDS, FaultSpec, FaultSpecError, parse_fault

__all__ = ["KINDS", "FaultSpec", "FaultSpecError", "Injector", "parse_fault"]
