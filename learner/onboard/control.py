"""From a controller's normalised sub-actions to RC channel pulses for MSP_SET_RAW_RC.

A sub-action is four numbers in [-1, 1]: (roll, pitch, yaw, throttle). Each is scaled by its control limit
to a stick deflection, then to a pulse 1500 +- 500 us: in Betaflight's angle mode a roll or pitch deflection
d asks for 55 d degrees of tilt, a yaw deflection asks for a rate, and throttle 0 (centre stick) roughly
hovers because the flight controller's throttle limit is set so (the paper: "a throttle application of 0
approximately keeps the drone hovering"). Stick conventions are Betaflight's: roll > 0 rolls right, pitch > 0
pitches nose down (forward), yaw > 0 turns the nose right (clockwise seen from above).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

MID_US, HALF_RANGE_US = 1500, 500
ANGLE_LIMIT_DEG = 55.0  # Betaflight's level angle limit: full roll or pitch stick asks for this tilt


@dataclass(frozen=True)
class ControlLimits:
    """[control] table: the largest stick deflection (0..1) each normalised channel may ask for."""

    roll: float = 0.4  # 22 degrees of tilt
    pitch: float = 0.4
    yaw: float = 0.3  # about 76 deg/s with Betaflight's default rates
    throttle: float = 0.5
    smoothing: int = 6  # moving average over the last 6 sub-actions (54 ms), the paper's
    yaw_enabled: bool = False

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "yaw", "throttle"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"control limit {name}={value!r} must be in (0, 1]")
        if not 1 <= self.smoothing <= 64:
            raise ValueError(f"control smoothing={self.smoothing!r} must be 1..64 sub-actions")

    @property
    def scale(self) -> np.ndarray:
        return np.array([self.roll, self.pitch, self.yaw, self.throttle])


def squash(raw: np.ndarray) -> np.ndarray:
    """A controller's unbounded output -> [-1, 1] (the paper's tanh)."""
    return np.tanh(raw)


class CommandShaper:
    """Smooths sub-actions over the last `smoothing` of them and maps them to AETR pulses (roll, pitch,
    throttle, yaw), holding yaw at centre when yaw actuation is disabled."""

    def __init__(self, limits: ControlLimits) -> None:
        self.limits = limits
        self._recent: deque[list[float]] = deque(maxlen=limits.smoothing)
        self._scale = limits.scale.tolist()

    def reset(self) -> None:
        self._recent.clear()

    def __call__(self, sub_action: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """(the smoothed, clipped sub-action actually flown, [roll, pitch, throttle, yaw] pulses in us)."""
        # Python floats, 111 times a flight-second: numpy's clip, mean and round on the 6 x 4 window cost
        # 30 us where this costs 2, with the same operations in the same order (numpy's mean over axis 0 adds
        # rows first to last, then divides; its round, like Python's, rounds half to even).
        a = [min(max(v, -1.0), 1.0) for v in np.asarray(sub_action, dtype=np.float64).tolist()]
        if not self.limits.yaw_enabled:
            a[2] = 0.0
        self._recent.append(a)
        n = len(self._recent)
        flown = [sum(column[1:], column[0]) / n for column in zip(*self._recent, strict=True)]
        roll, pitch, yaw, throttle = (
            round(MID_US + HALF_RANGE_US * (v * limit)) for v, limit in zip(flown, self._scale, strict=True)
        )
        return np.array(flown), [roll, pitch, throttle, yaw]
