"""The training presets' data (learner/configs/presets.toml): reading, overlaying, and `--set` overrides.

Light on purpose (no torch): the command line lists the presets without loading the training code. The typed
config they resolve to is learner/training/train.py's TrainConfig (`load_config`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from learner.paths import CONFIG_DIR

PRESETS_FILE = CONFIG_DIR / "presets.toml"


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` laid on `base`, table by table."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def presets() -> dict[str, dict[str, Any]]:
    """learner/configs/presets.toml: {"configurations": {name: overlay}, "presets": {name: overlay}}."""
    with open(PRESETS_FILE, "rb") as fh:
        return tomllib.load(fh)


def overlay(name: str, table: dict[str, dict[str, Any]], seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """A preset by name, or a TOML file, with the overlays it names applied first."""
    if name in table:
        raw = dict(table[name])
    elif name.endswith(".toml") and Path(name).is_file():
        with open(name, "rb") as fh:
            raw = tomllib.load(fh)
    else:
        raise ValueError(f"preset {name!r}: neither one of {sorted(table)} nor a TOML file")
    if name in seen:
        raise ValueError(f"preset {name!r} names itself among its overlays: {' -> '.join((*seen, name))}")
    out: dict[str, Any] = {}
    for base in raw.pop("overlays", []):
        out = merge(out, overlay(base, table, (*seen, name)))
    return merge(out, raw)


def composed(config: str, preset: str) -> dict[str, Any]:
    """The overlay of the drone configuration, then of each comma-separated preset (or TOML file) left to right;
    a preset's `configurations.<config>` table lands after the rest of it. A `pipeline` table (the schedule of
    `flyhil reproduce`) stays in the result for the harness to take out."""
    tables = presets()
    if config not in tables["configurations"]:
        raise ValueError(f"configuration {config!r}: one of {sorted(tables['configurations'])}")
    out = dict(tables["configurations"][config])
    for name in filter(None, (n.strip() for n in preset.split(","))):
        over = overlay(name, tables["presets"])
        per = over.pop("configurations", {})
        out = merge(merge(out, over), per.get(config, {}))
    return out


def parse_set(items: list[str]) -> dict[str, Any]:
    """`--set agent.horizon=10 data.window=60` as nested overrides; each value is read as TOML (a bare word that
    is not TOML is a string)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. agent.horizon=10")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out
