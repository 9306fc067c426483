"""The sensors' mount poses on the frame, by airframe name: airframes/<name>.toml (see flyhil_quad_tof.toml).

The dataclasses and the reader live in learner/onboard/tof_layout.py, as the onboard code needs them too.
"""

from __future__ import annotations

from harness.paths import data_dir
from learner.onboard.tof_layout import TofLayout, TofMount, read_layout

__all__ = ["TofLayout", "TofMount", "load_layout"]


def load_layout(name: str = "flyhil_quad_tof") -> TofLayout:
    return read_layout(data_dir("airframes") / f"{name}.toml")
