"""Fault specs: what a scenario file's `[[faults]]` entry says, checked against the table of known kinds.

Every fault has a kind, a start time and a duration (seconds of flight: 0 is the controller's first 72 ms
step, after boot and arming; the duration defaults to the rest of the flight) and, for kinds that have one,
a severity in the kind's range. Some kinds take extra keys (which sensor, which motor, a wind heading).
Kinds marked `at_start` change the airframe for the whole flight (start 0, no duration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Kind:
    family: str
    severity: str  # what the severity means, for the docs and error messages; "" for on/off faults
    severity_range: tuple[float, float] | None  # closed range; None: an on/off fault without a severity
    params: dict[str, tuple[float, float, float | None]] = field(default_factory=dict)  # name: (lo, hi, default)
    at_start: bool = False
    needs_duration: bool = False


SENSOR = {"sensor": (0, 23, None)}
HEADING = {"heading_deg": (-360.0, 360.0, 0.0)}

KINDS: dict[str, Kind] = {
    # motion capture
    "mocap_dropout": Kind("mocap", "probability that a frame is lost", (0.0, 1.0)),
    "mocap_freeze": Kind("mocap", "", None),
    "mocap_latency": Kind("mocap", "added delay, s", (0.0, 2.0)),
    "mocap_jump": Kind("mocap", "position offset, m", (0.0, 3.0), HEADING),
    # LiDAR and its bus
    "tof_fail": Kind("lidar", "", None, SENSOR),
    "tof_status_error": Kind("lidar", "probability that a reading carries a signal-fail status", (0.0, 1.0), SENSOR),
    "tof_stuck": Kind("lidar", "", None, SENSOR),
    "tof_ambient": Kind("lidar", "ambient light, 0 dark .. 1 the datasheet's strong light", (0.0, 1.0)),
    "i2c_nack": Kind("lidar", "probability that a transaction is NACKed", (0.0, 1.0)),
    "i2c_stall": Kind("lidar", "", None),
    # the FC's serial link
    "serial_loss": Kind("serial", "probability that a byte is lost", (0.0, 1.0)),
    "serial_corrupt": Kind("serial", "probability that a byte has a bit flipped", (0.0, 1.0)),
    "serial_silent": Kind("serial", "", None),
    # battery
    "battery_low": Kind("battery", "state of charge at power-on", (0.0, 1.0), at_start=True),
    "battery_weak_cell": Kind("battery", "internal resistance factor (capacity divided by it)", (1.0, 10.0)),
    # airframe
    "motor_loss": Kind("airframe", "fraction of the motor's thrust lost", (0.0, 1.0), {"motor": (1, 4, None)}),
    "payload": Kind(
        "airframe",
        "added mass, kg",
        (0.0, 1.0),
        {"offset_x_m": (-0.3, 0.3, 0.0), "offset_y_m": (-0.3, 0.3, 0.0), "offset_z_m": (-0.3, 0.3, 0.0)},
        at_start=True,
    ),
    "wind_steady": Kind("airframe", "wind speed, m/s", (0.0, 10.0), HEADING),
    "wind_gust": Kind(
        "airframe", "peak speed of a 1-cosine gust over the duration, m/s", (0.0, 10.0), HEADING, needs_duration=True
    ),
    "wind_turbulence": Kind(
        "airframe",
        "horizontal turbulence intensity sigma, m/s (vertical: half)",
        (0.0, 5.0),
        {"length_m": (0.1, 100.0, 1.0), "airspeed_mps": (0.1, 20.0, 1.0)},
    ),
    # timing
    "loop_overrun": Kind(
        "timing", "how late a 72 ms cycle's action goes out, s", (0.0, 1.0), {"probability": (0.0, 1.0, 1.0)}
    ),
    "mocap_jitter": Kind("timing", "std of the mocap capture timestamps, s", (0.0, 0.05)),
}

BASE_KEYS = ("kind", "start_s", "duration_s", "severity")


class FaultSpecError(ValueError):
    """A bad fault spec; `field` names the offending key."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(message)
        self.field = field_name


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    start_s: float = 0.0
    duration_s: float = math.inf
    severity: float = 1.0
    params: tuple[tuple[str, float], ...] = ()

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def param(self, name: str) -> float:
        return dict(self.params)[name]

    @property
    def label(self) -> str:
        extra = "".join(f" {k}={v:g}" for k, v in self.params if KINDS[self.kind].params[k][2] is None)
        return self.kind + extra


def _number(raw: dict, key: str, default: float | None) -> float:
    if key not in raw:
        if default is None:
            raise FaultSpecError(key, f"missing the field {key!r}")
        return default
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FaultSpecError(key, f"{key} must be a finite number, not {value!r}")
    return float(value)


def parse_fault(raw: dict) -> FaultSpec:
    """One `[[faults]]` table -> a checked FaultSpec; FaultSpecError names the field that is wrong."""
    kind_name = raw.get("kind")
    if kind_name not in KINDS:
        raise FaultSpecError("kind", f"unknown fault kind {kind_name!r}; known: {sorted(KINDS)}")
    kind = KINDS[kind_name]
    for key in raw:
        if key not in BASE_KEYS and key not in kind.params:
            raise FaultSpecError(key, f"unknown key {key!r} for {kind_name}; it takes {[*BASE_KEYS, *kind.params]}")
    start = _number(raw, "start_s", 0.0)
    duration = _number(raw, "duration_s", math.inf) if "duration_s" in raw else math.inf
    if start < 0:
        raise FaultSpecError("start_s", f"start_s={start} must be >= 0")
    if duration < 0:
        raise FaultSpecError("duration_s", f"duration_s={duration} must be >= 0")
    if kind.needs_duration and not math.isfinite(duration):
        raise FaultSpecError("duration_s", f"{kind_name} needs a duration_s")
    if kind.at_start and (start != 0 or "duration_s" in raw):
        field_name = "start_s" if start != 0 else "duration_s"
        raise FaultSpecError(field_name, f"{kind_name} acts for the whole flight: no start_s or duration_s")
    if kind.severity_range is None:
        if "severity" in raw:
            raise FaultSpecError("severity", f"{kind_name} is on or off: it takes no severity")
        severity = 1.0
    else:
        severity = _number(raw, "severity", None)
        lo, hi = kind.severity_range
        if not lo <= severity <= hi:
            raise FaultSpecError("severity", f"severity={severity} of {kind_name} ({kind.severity}) must be in "
                                 f"[{lo:g}, {hi:g}]")  # fmt: skip
    params = []
    for name, (lo, hi, default) in kind.params.items():
        value = _number(raw, name, default)
        if not lo <= value <= hi or (default is None and value != int(value)):
            raise FaultSpecError(name, f"{name}={value} of {kind_name} must be {'an integer ' * (default is None)}"
                                 f"in [{lo:g}, {hi:g}]")  # fmt: skip
        params.append((name, value))
    return FaultSpec(kind_name, start, duration, severity, tuple(params))
