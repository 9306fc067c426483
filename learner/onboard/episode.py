"""The recorded-flight format: one compressed .npz per episode plus an index.json, written atomically.

This is the contract between the flight recorder (which writes it during `flyhil collect`) and the training
job (which reads it). An episode holds, per 72 ms model step t:

  t_s[t]            time of the step boundary, seconds since the episode began
  obs[t]            the processed, normalised observation assembled from the measurements received in the
                    window (t-1, t]; obs_slices names which columns belong to which stream
  actions[t]        the 8 sub-actions (9 ms each) flown in the window (t, t+1], normalised to [-1, 1],
                    channels (roll, pitch, yaw, throttle): so obs[t+1] is the first observation they affect
  goal[t]           the goal marker pose in the cage frame, (x, y, z, qw, qx, qy, qz), unprocessed
  position[t], velocity[t], yaw[t]   motion-capture truth at t (cage frame), for rewards and relabelling
  reward[t]         the paper's reward at t (learner.model.reward.reward)

plus every raw stream with its own timestamps (raw[name] is an (N, 1 + dims) array: time, values), the
drone configuration, the seed, the code version and any other metadata. Writes go to a temporary file in
the same folder and are renamed into place, so a crash or kill -9 loses at most the episode in progress
and never leaves a half-written file or index behind.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learner.model.inputs import CHANNELS
from learner.paths import atomic_write
from learner.timing import STEP_S, SUB_ACTIONS

INDEX = "index.json"
FORMAT_VERSION = 1


class EpisodeError(ValueError):
    """An episode that cannot be used; the message starts with the episode's name."""


@dataclass
class Episode:
    name: str
    config: str  # drone configuration: mocapvel, mocap, lidarvel or lidar
    seed: int
    t_s: np.ndarray  # (T,) float64
    obs: np.ndarray  # (T, D) float32
    obs_slices: dict[str, tuple[int, int]]  # stream name -> [start, stop) columns of obs
    actions: np.ndarray  # (T, 8, 4) float32
    goal: np.ndarray  # (T, 7) float32
    position: np.ndarray  # (T, 3) float32
    velocity: np.ndarray  # (T, 3) float32
    yaw: np.ndarray  # (T,) float32
    reward: np.ndarray  # (T,) float32
    yaw_enabled: bool = False
    raw: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)  # code version, controller, config text, ...

    def __len__(self) -> int:
        return len(self.t_s)

    def validate(self, required_streams: tuple[str, ...] = ()) -> None:
        """Raise EpisodeError (naming the episode) for NaN, a time gap, bad shapes or a missing stream."""
        n = len(self.t_s)
        shapes = {
            "obs": (n, self.obs.shape[1] if self.obs.ndim == 2 else -1),
            "actions": (n, SUB_ACTIONS, len(CHANNELS)),
            "goal": (n, 7),
            "position": (n, 3),
            "velocity": (n, 3),
            "yaw": (n,),
            "reward": (n,),
        }
        for key, shape in shapes.items():
            if getattr(self, key).shape != shape:
                raise EpisodeError(f"{self.name}: {key} has shape {getattr(self, key).shape}, expected {shape}")
        for key in ("t_s", *shapes):
            bad = ~np.isfinite(getattr(self, key))
            if bad.any():
                step = int(np.argwhere(bad)[0][0])
                raise EpisodeError(f"{self.name}: {key} is not finite at step {step}")
        gaps = np.flatnonzero(np.abs(np.diff(self.t_s) - STEP_S) > 0.25 * STEP_S)
        if gaps.size:
            i = int(gaps[0])
            raise EpisodeError(
                f"{self.name}: time gap between steps {i} and {i + 1} "
                f"({self.t_s[i]:.3f} s -> {self.t_s[i + 1]:.3f} s; steps are {STEP_S * 1000:.0f} ms)"
            )
        missing = [s for s in required_streams if s not in self.obs_slices]
        if missing:
            raise EpisodeError(f"{self.name}: stream(s) {missing} missing for config {self.config!r}")
        if np.any(np.abs(self.actions) > 1.0 + 1e-6):
            raise EpisodeError(f"{self.name}: actions outside the normalised range [-1, 1]")


def save_episode(ep: Episode, folder: str | Path) -> Path:
    """Write `ep` as folder/<name>.npz, then add it to folder/index.json; both atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ep.validate()
    header = {
        "format_version": FORMAT_VERSION,
        "name": ep.name,
        "config": ep.config,
        "seed": ep.seed,
        "yaw_enabled": ep.yaw_enabled,
        "obs_slices": {k: list(v) for k, v in ep.obs_slices.items()},
        "raw_streams": sorted(ep.raw),
        "meta": ep.meta,
    }
    arrays = {k: getattr(ep, k) for k in ("t_s", "obs", "actions", "goal", "position", "velocity", "yaw", "reward")}
    arrays |= {f"raw/{k}": v for k, v in ep.raw.items()}
    path = folder / f"{ep.name}.npz"
    atomic_write(path, lambda fh: np.savez_compressed(fh, header=np.array(json.dumps(header)), **arrays))
    index = read_index(folder)
    index[ep.name] = {"file": path.name, "steps": len(ep), "config": ep.config, "seed": ep.seed}
    atomic_write(folder / INDEX, lambda fh: fh.write(json.dumps(index, indent=1, sort_keys=True).encode()))
    return path


def read_index(folder: str | Path) -> dict[str, dict]:
    """The index of a data folder: episode name -> {file, steps, config, seed}. Empty when there is none."""
    path = Path(folder) / INDEX
    if not path.exists():
        return {}
    return json.loads(path.read_text())


def load_episode(path: str | Path) -> Episode:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("format_version") != FORMAT_VERSION:
                raise EpisodeError(
                    f"{path.stem}: format version {header.get('format_version')!r} is not {FORMAT_VERSION}"
                )
            arrays = {k: z[k] for k in z.files if k != "header" and not k.startswith("raw/")}
            raw = {k[4:]: z[k] for k in z.files if k.startswith("raw/")}
    except (OSError, ValueError, KeyError) as e:
        if isinstance(e, EpisodeError):
            raise
        raise EpisodeError(f"{path.stem}: cannot read {path}: {e}") from e
    return Episode(
        name=header["name"],
        config=header["config"],
        seed=header["seed"],
        yaw_enabled=header["yaw_enabled"],
        obs_slices={k: tuple(v) for k, v in header["obs_slices"].items()},
        raw=raw,
        meta=header["meta"],
        **arrays,
    )


def load_folder(folder: str | Path, required_streams: tuple[str, ...] = ()) -> list[Episode]:
    """Every episode the index lists, validated, in name order."""
    folder = Path(folder)
    index = read_index(folder)
    if not index:
        raise FileNotFoundError(f"no episodes in {folder} (no {INDEX}, or it is empty)")
    episodes = [load_episode(folder / entry["file"]) for _, entry in sorted(index.items())]
    for ep in episodes:
        ep.validate(required_streams)
    return episodes
