"""Scenario files (scenarios/*.toml): start/goal pairs in the cage and the rules that judge a flight.

A file holds the rules at its top level and one table per setting, each with its pairs:

    time_limit_s = 25.0
    [settings.yaw_off]
    yaw = false
    [[settings.yaw_off.pairs]]
    start = [-1.0, -1.0]      # on the floor, cage frame (x, y), m
    start_yaw_deg = 0.0       # yaw off: one of the four cardinal directions
    marker = [1.0, 1.0, 0.0]  # the goal marker; the goal is hover_height_m above it

With yaw active, a pair's `start_yaw_deg` (any angle) is its start yaw where it is given; where it is absent
the start yaw is drawn per flight from the flight's seed. The goal yaw is the setting's fixed `goal_yaw_deg`.
Every error names the file, the line and the field.

Fault scenarios (scenarios/faults/*.toml) name a `base` file (relative to themselves) whose rules and
settings they fly, may override its rules, and add a `[[faults]]` list (harness/faults/spec.py: kind,
start_s, duration_s, severity and the kind's own keys). All faults of a file act together in each flight.
One entry's `severity` (or, for an on/off kind, its `duration_s`) may be a list: the file is then flown
once per value (a sweep), each a fault case of its own:

    base = "../fly_to_marker.toml"
    [[faults]]
    kind = "mocap_dropout"
    start_s = 2.0
    duration_s = 1.0
    severity = [0.25, 0.5, 1.0]
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from harness.cage import CageConfig
from harness.faults import FaultSpec, FaultSpecError, parse_fault
from learner.paths import data_dir

WALL_CLEARANCE_M = 0.2  # starts and goals keep the 0.14 m bumper and a little more off walls and ceiling


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class Rules:
    hover_height_m: float = 1.0
    success_radius_m: float = 0.30
    success_yaw_deg: float = 15.0
    success_hold_s: float = 3.0
    final_error_s: float = 1.0
    time_limit_s: float = 25.0  # the paper's slowest mean time to success was 17 s


@dataclass(frozen=True)
class Pair:
    index: int
    start: tuple[float, float]
    start_yaw_deg: float | None  # None (yaw active only): drawn per flight from its seed
    marker: tuple[float, float, float]


@dataclass(frozen=True)
class Setting:
    name: str
    yaw: bool
    goal_yaw_deg: float
    pairs: tuple[Pair, ...]


@dataclass(frozen=True)
class FaultCase:
    """The faults one flight meets; `level` is the swept severity or duration (NaN when nothing is swept)."""

    label: str
    level: float
    faults: tuple[FaultSpec, ...]


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    rules: Rules
    settings: dict[str, Setting]
    fault_cases: tuple[FaultCase, ...] = ()

    def goal(self, setting: Setting, pair: Pair) -> tuple[tuple[float, float, float], float]:
        """The goal position (hover_height_m over the marker) and goal yaw in radians."""
        x, y, z = pair.marker
        yaw = math.radians(setting.goal_yaw_deg if setting.yaw else pair.start_yaw_deg)
        return (x, y, z + self.rules.hover_height_m), yaw


def _line_of(text: str, table: str, index: int | None, key: str | None) -> int:
    """The 1-based line of `key` inside the index-th [[table]] (or [table]); the table's own line if absent."""
    lines = text.splitlines()
    header = re.compile(r"^\s*\[\[\s*" + re.escape(table) + r"\s*\]\]" if index is not None
                        else r"^\s*\[\s*" + re.escape(table) + r"\s*\]")  # fmt: skip
    starts = [i for i, line in enumerate(lines) if header.match(line)]
    if not starts:
        return 1
    begin = starts[index if index is not None and index < len(starts) else 0]
    if key is None:
        return begin + 1
    for i in range(begin + 1, len(lines)):
        if lines[i].lstrip().startswith("["):
            break
        if re.match(r"^\s*" + re.escape(key) + r"\s*=", lines[i]):
            return i + 1
    return begin + 1


def load_scenario(path: str | Path, cage: CageConfig | None = None) -> Scenario:
    path = Path(path)
    if not path.is_file():
        candidate = data_dir("scenarios") / path.name
        if not candidate.is_file():
            raise FileNotFoundError(f"scenario file {path} does not exist")
        path = candidate
    text = path.read_text()
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: {e}") from e
    cage = cage or CageConfig()

    def fail(line: int, message: str) -> ScenarioError:
        return ScenarioError(f"{path}:{line}: {message}")

    rule_names = {f.name for f in fields(Rules)}
    unknown = sorted(set(raw) - rule_names - {"name", "settings", "base", "faults"})
    if unknown:
        raise fail(_find_key(text, unknown[0]), f"unknown key {unknown[0]!r}")
    base = None
    if "base" in raw:
        base_path = path.parent / str(raw["base"])
        if not base_path.is_file():
            raise fail(_find_key(text, "base"), f"base scenario {base_path} does not exist")
        base = load_scenario(base_path, cage)
        if base.fault_cases:
            raise fail(_find_key(text, "base"), f"base scenario {base_path} has faults of its own")
    inherited = asdict(base.rules) if base is not None else {}
    rules = Rules(**(inherited | {k: float(v) for k, v in raw.items() if k in rule_names}))
    for f in fields(Rules):
        if not getattr(rules, f.name) > 0:
            raise fail(_find_key(text, f.name), f"{f.name} must be positive")
    settings = {}
    for name, s in raw.get("settings", {}).items():
        table = f"settings.{name}"
        for key in set(s) - {"yaw", "goal_yaw_deg", "pairs"}:
            raise fail(_line_of(text, table, None, key), f"unknown key {key!r} in [{table}]")
        if "yaw" not in s:
            raise fail(_line_of(text, table, None, None), f"[{table}] is missing the field 'yaw'")
        pairs = []
        for i, p in enumerate(s.get("pairs", [])):
            ptable = f"{table}.pairs"
            for key in set(p) - {"start", "start_yaw_deg", "marker"}:
                raise fail(_line_of(text, ptable, i, key), f"unknown key {key!r} in pair {i + 1}")
            for key in ("start", "marker") + (() if s["yaw"] else ("start_yaw_deg",)):
                if key not in p:
                    raise fail(_line_of(text, ptable, i, None), f"pair {i + 1} is missing the field {key!r}")
            start, marker = tuple(map(float, p["start"])), tuple(map(float, p["marker"]))
            yaw_deg = float(p["start_yaw_deg"]) if "start_yaw_deg" in p else None
            if yaw_deg is not None and not math.isfinite(yaw_deg):
                raise fail(_line_of(text, ptable, i, "start_yaw_deg"), f"pair {i + 1}: start_yaw_deg must be finite")
            if len(start) != 2 or not cage.contains((*start, 1.0), margin=-WALL_CLEARANCE_M):
                raise fail(_line_of(text, ptable, i, "start"), f"pair {i + 1}: start {start} is not on the floor "
                           "at least 0.2 m inside the cage")  # fmt: skip
            goal_z = marker[2] + rules.hover_height_m if len(marker) == 3 else math.nan
            if len(marker) != 3 or not cage.contains((marker[0], marker[1], goal_z), margin=-WALL_CLEARANCE_M):
                raise fail(_line_of(text, ptable, i, "marker"), f"pair {i + 1}: marker {marker} puts the goal "
                           "outside the cage (or within 0.2 m of a wall)")  # fmt: skip
            if not s["yaw"] and yaw_deg % 90 != 0:  # present: checked above
                raise fail(_line_of(text, ptable, i, "start_yaw_deg"), f"pair {i + 1}: with yaw off the drone "
                           f"faces a cardinal direction, not {yaw_deg} deg")  # fmt: skip
            pairs.append(Pair(i, start, yaw_deg, marker))
        if not pairs:
            raise fail(_line_of(text, table, None, None), f"[{table}] has no pairs")
        settings[name] = Setting(name, bool(s["yaw"]), float(s.get("goal_yaw_deg", 0.0)), tuple(pairs))
    if base is not None and not settings:
        settings = dict(base.settings)
    if not settings:
        raise fail(1, "no [settings.*] tables")
    cases = _fault_cases(raw.get("faults", []), text, fail)
    return Scenario(str(raw.get("name", path.stem)), path, rules, settings, cases)


def _fault_cases(entries: list, text: str, fail) -> tuple[FaultCase, ...]:
    """The [[faults]] list -> one fault case, or one per value of the single swept severity or duration."""
    if not isinstance(entries, list):
        raise fail(_find_key(text, "faults"), "faults must be a [[faults]] list of tables")
    swept = [(i, k) for i, e in enumerate(entries) if isinstance(e, dict)
             for k in ("severity", "duration_s") if isinstance(e.get(k), list)]  # fmt: skip
    if len(swept) > 1:
        i, key = swept[1]
        raise fail(_line_of(text, "faults", i, key), "only one fault field may be swept (a list) per file")
    values = entries[swept[0][0]][swept[0][1]] if swept else [math.nan]
    if not values:
        raise fail(_line_of(text, "faults", swept[0][0], swept[0][1]), "a sweep needs at least one value")
    cases = []
    for value in values:
        specs = []
        for i, entry in enumerate(entries):
            one = entry | {swept[0][1]: value} if swept and i == swept[0][0] else entry
            try:
                specs.append(parse_fault(one))
            except FaultSpecError as e:
                raise fail(_line_of(text, "faults", i, e.field), f"fault {i + 1}, field {e.field!r}: {e}") from e
        if specs:
            label = " + ".join(s.label for s in specs) + (f" ({swept[0][1]})" if swept else "")
            cases.append(FaultCase(label, float(value), tuple(specs)))
    return tuple(cases)


def _find_key(text: str, key: str) -> int:
    for i, line in enumerate(text.splitlines()):
        if re.match(r"^\s*" + re.escape(key) + r"\s*=", line):
            return i + 1
    return 1


PAIR_EXTENT_M = 1.1  # random starts and markers: as far from the centre as the nine pairs of fly_to_marker go
MARKER_HEIGHTS_M = (0.0, 0.3)  # on the floor or on the 0.3 m box, as there


def random_pairs(like: Scenario, count: int, seed: int) -> str:
    """A scenario file's text: the rules and settings of `like`, each setting with `count` start/goal pairs
    drawn from `seed`, uniform within PAIR_EXTENT_M of the centre (and with yaw off a cardinal start yaw; with yaw
    active none, so each flight draws its own), for flying a controller where nobody tuned it."""
    if not 1 <= count <= 1000:
        raise ValueError(f"count={count!r} must be 1..1000")
    rng = np.random.default_rng(seed)
    r = PAIR_EXTENT_M
    lines = [f'name = "random_pairs_seed{seed}"', f"# {count} pairs per setting drawn by `flyhil pairs --seed {seed}`;"
             f" rules and settings of {like.path.name}"]  # fmt: skip
    lines += [f"{k} = {v!r}" for k, v in asdict(like.rules).items()]
    for name, setting in like.settings.items():
        lines += [
            "",
            f"[settings.{name}]",
            f"yaw = {str(setting.yaw).lower()}",
            f"goal_yaw_deg = {setting.goal_yaw_deg!r}",
        ]
        for _ in range(count):
            start = [round(float(v), 2) for v in rng.uniform(-r, r, 2)]
            marker = [round(float(v), 2) for v in rng.uniform(-r, r, 2)] + [float(rng.choice(MARKER_HEIGHTS_M))]
            yaw_deg = 90 * int(rng.integers(4))  # drawn for every setting, so the same seed draws the same pairs
            lines += ["", f"[[settings.{name}.pairs]]", f"start = {start}", f"marker = {marker}"]
            lines += [] if setting.yaw else [f"start_yaw_deg = {yaw_deg}"]
    return "\n".join(lines) + "\n"
