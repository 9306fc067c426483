"""The emulated VL53L1X time-of-flight sensors: register-level parts, their optics, and the drone's ring."""

from harness.tof.layout import TofLayout, TofMount, load_layout
from harness.tof.model import Obstacle, Scene, Surfaces, TofModelConfig
from harness.tof.ring import TofRing
from harness.tof.vl53l1x import VL53L1X

__all__ = [
    "VL53L1X",
    "Obstacle",
    "Scene",
    "Surfaces",
    "TofLayout",
    "TofModelConfig",
    "TofMount",
    "TofRing",
    "load_layout",
]
