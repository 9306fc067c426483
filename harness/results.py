"""RESULTS.md, generated from the committed result rows under results/ (`flyhil results`).

Each row is a folder results/<row-id>/ with the results.csv that `flyhil evaluate` wrote and a row.json that says
what flew: the configuration and setting, the controller and its model's provenance, the preset it was trained
with, the goal trim, where the relative goal's position came from, the scenario file, the seed, the command and
the commit it ran at. A row flown by `flyhil evaluate --realtime` (the onboard program in its own process on the
wall clock) says `"mode": "realtime"` and keeps the evaluation's timing.json (each flight's wall-clock figures);
RESULTS.md shows it beside its lockstep twin (the row of the same command in lockstep), with the wall-clock
tables made from its timing.json. The figures are computed as the evaluate report computes them (harness/report.py): the
success rate over all the row's flights, the time to success and the final errors as mean ± std (numpy's std, the
population one) over the successful flights whose value is finite, the wall hits over all flights.

Standard library only, and nothing from learner/: the paper's figures are read from harness/report.py's source,
not imported, so that generating (and checking) the results needs neither numpy nor torch. Only `flyhil results
add` (add_rows: a row from a folder that `flyhil evaluate` wrote) imports the learner, inside its functions, to read
the model's provenance and where its controller takes its trim and position from.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import shlex
import shutil
import statistics
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from harness import NINE_PAIRS

ROOT = Path(__file__).resolve().parents[1]  # the checkout that holds results/ and RESULTS.md
RESULTS_MD = "RESULTS.md"
README = "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

# row.json's fields; each must be present (null where it does not apply, as a PID row's model fields).
REQUIRED = ("configuration", "setting", "controller", "model_sha256", "model_commit", "trained_from", "preset", "trim",
            "position", "scenarios", "seed", "command", "evaluated_at", "wall_s")  # fmt: skip
CSV_COLUMNS = ("setting", "config", "success", "time_to_success_s", "final_position_error_cm", "final_yaw_error_deg",
               "hit_wall", "disarmed", "error")  # fmt: skip

SETTING_ORDER = ("yaw_off", "yaw_on")
SETTING_NAMES = {"yaw_off": "Yaw disabled", "yaw_on": "Yaw active"}
CONFIG_ORDER = ("mocapvel", "mocap", "lidarvel", "lidar")
FALLBACK_CONFIG_NAMES = {"mocapvel": "MocapVel", "mocap": "Mocap", "lidarvel": "LiDARVel", "lidar": "LiDAR"}
POSITIONS = ("measured", "readout", "n/a")
TRIMS = ("auto", "off", "mocap", "tof", "readout", "n/a")  # --trim, or n/a for the PID
MODES = ("lockstep", "realtime")  # row.json's "mode"; a row without one is lockstep
TIMING = "timing.json"  # a real-time row's per-flight wall-clock figures, as `flyhil evaluate --realtime` wrote them
SWEEPS = Path("results") / "sweeps"  # `flyhil results add-sweep`: a sweep's flights per seed, and its sweep.json
REALTIME_NOTE = "docs/experiments/realtime.md"  # the reading of the real-time rows, linked from RESULTS.md
ABLATIONS = Path("docs") / "experiments" / "ablation"  # a committed `flyhil ablate` folder each (--export)
LEARNER_DOC = Path("docs") / "learner.md"  # its departures table's MEASURED column is written from ABLATIONS
MEASURED = "measured benefit"
MOOT = "not run: acts from round 1"  # worth.csv's reading of a variant that the round0 protocol does not run
PENDING = "not yet run"  # worth.csv's reading of a variant with no seed done in both it and its base row
DEPARTURES = "## Departures from the paper"  # the section of LEARNER_DOC that holds the departures table
ABLATION_DEFAULTS = {"yaw": "off", "protocol": "round0"}  # an ablation file's keys that it may leave out
DIRECTION_WORDS = {"-": "removed", "+": "added"}  # worth.csv's direction, as the measured column says it
# The measures a departure's worth is read on: key, name, unit, decimals.
MEASURES = (("success", "success", "points", 0), ("error", "the final position", "cm", 2))


@dataclass(frozen=True)
class Flight:
    """The columns of one results.csv row that the table needs."""

    success: bool
    time_to_success_s: float
    final_position_error_cm: float
    final_yaw_error_deg: float
    hit_wall: bool
    disarmed: bool
    error: str


@dataclass(frozen=True)
class Stats:
    flights: int
    successes: int
    time_s: str
    position_cm: str
    yaw_deg: str
    wall_hits: int
    disarmed: int
    errors: int

    @property
    def success(self) -> str:
        return f"{100 * self.successes / self.flights:.0f}% ({self.successes}/{self.flights})"


@dataclass(frozen=True)
class Row:
    id: str
    meta: dict
    stats: Stats
    timing: tuple[dict, ...] = ()  # a real-time row's flights' wall-clock summaries (timing.json's "timing")

    @property
    def learnt(self) -> bool:
        return self.meta["controller"] != "pid"

    @property
    def mode(self) -> str:
        return self.meta.get("mode", "lockstep")

    @property
    def variant(self) -> int:
        """0: the default (trim auto); 1: trim off, relative position auto (measured where there is a mocap);
        2: the policy alone (trim off, --relative-position readout); 3: the PID."""
        if not self.learnt:
            return 3
        if self.meta["trim"] == "off":
            return 2 if self.meta.get("relative_position", self.meta["position"]) == "readout" else 1
        return 0

    def sort_key(self) -> tuple:
        m = self.meta
        return (_order(SETTING_ORDER, m["setting"]), _order(CONFIG_ORDER, m["configuration"]), self.variant,
                m["controller"], _order(MODES, self.mode), self.id)  # fmt: skip

    def twin_key(self) -> tuple:
        """What a lockstep row and a real-time row of the same command share: the model (by content), how it
        flew (trim, position source) and on what (scenario file, seed)."""
        m = self.meta
        return (m["scenarios"]["path"], m["scenarios"]["sha256"], m["seed"], m["setting"], m["configuration"],
                m["controller"], m["model_sha256"], m["trim"], m.get("relative_position"), m["position"])  # fmt: skip


def _order(order: tuple, value: str) -> tuple:
    return (order.index(value), "") if value in order else (len(order), value)


def mean_std(values: list[float], digits: int = 2) -> str:
    """As harness/report.py's _mean_std: the finite values' mean ± population std, or "–" where there are none."""
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return "–"
    return f"{statistics.fmean(v):.{digits}f} ± {statistics.pstdev(v):.{digits}f}"


def aggregate(flights: list[Flight], with_yaw: bool) -> Stats:
    """The report's table row for these flights (harness/report.py's table())."""
    if not flights:
        raise ValueError("no flights to aggregate")
    ok = [f for f in flights if f.success]
    return Stats(
        flights=len(flights),
        successes=len(ok),
        time_s=mean_std([f.time_to_success_s for f in ok]),
        position_cm=mean_std([f.final_position_error_cm for f in ok]),
        yaw_deg=mean_std([f.final_yaw_error_deg for f in ok]) if with_yaw else "–",
        wall_hits=sum(f.hit_wall for f in flights),
        disarmed=sum(f.disarmed for f in flights),
        errors=sum(bool(f.error) for f in flights),
    )


def across_seeds(flights: dict[int, list[Flight]]) -> dict[str, str | int]:
    """One controller on one scenario file, trained with several seeds: each seed's success rate and final position
    error (the mean over its successful flights), their mean ± population sd across the seeds, and the wall hits
    and failed flights of all seeds."""
    rates, errors, per_seed = [], [], []
    for seed, fs in flights.items():
        ok = [f.final_position_error_cm for f in fs if f.success and math.isfinite(f.final_position_error_cm)]
        error = statistics.fmean(ok) if ok else math.nan
        rates.append(100 * sum(f.success for f in fs) / len(fs))
        errors.append(error)
        per_seed.append(f"{seed}: {sum(f.success for f in fs)}/{len(fs)}, {error:.2f} cm")
    return {"success_pct": mean_std(rates, 0), "position_cm": mean_std(errors), "per_seed": "; ".join(per_seed),
            "wall_hits": sum(f.hit_wall for fs in flights.values() for f in fs),
            "errors": sum(bool(f.error) for fs in flights.values() for f in fs)}  # fmt: skip


def _bool(text: str, where: str) -> bool:
    if text not in ("True", "False"):
        raise ValueError(f"{where}: {text!r} is not True or False")
    return text == "True"


def read_flights(path: Path, setting: str, config: str) -> list[Flight]:
    """results.csv's flights; every one must be of the row's setting and configuration."""
    if not path.is_file():
        raise ValueError(f"{path}: missing (each row needs the results.csv that flyhil evaluate wrote)")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        flights = []
        for n, r in enumerate(reader, start=2):
            where = f"{path}:{n}"
            if (r["setting"], r["config"]) != (setting, config):
                raise ValueError(f"{where}: a flight of {r['setting']}/{r['config']}, the row is {setting}/{config}")
            try:
                flight = Flight(_bool(r["success"], where), float(r["time_to_success_s"]),
                                float(r["final_position_error_cm"]), float(r["final_yaw_error_deg"]),
                                _bool(r["hit_wall"], where), _bool(r["disarmed"], where), r["error"])  # fmt: skip
            except ValueError as e:
                raise ValueError(f"{where}: {e}") from None
            flights.append(flight)
    if not flights:
        raise ValueError(f"{path}: no flights")
    return flights


def read_timing(path: Path, flights: int, setting: str, config: str) -> tuple[dict, ...]:
    """timing.json's per-flight wall-clock summaries: one per flight of the row, of its setting and
    configuration, each with the onboard program's timing table (figure -> {n, p50, p99, max}, overruns, ...)."""
    if not path.is_file():
        raise ValueError(f"{path}: missing (a real-time row keeps the timing.json that flyhil evaluate --realtime "
                         "wrote)")  # fmt: skip
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    if not isinstance(entries, list) or len(entries) != flights:
        raise ValueError(f"{path}: not a list of the row's {flights} flights")
    for n, e in enumerate(entries):
        if not (isinstance(e, dict) and isinstance(e.get("timing"), dict)):
            raise ValueError(f"{path}: flight {n} has no timing table")
        if (e.get("setting"), e.get("config")) != (setting, config):
            raise ValueError(f"{path}: flight {n} is of {e.get('setting')}/{e.get('config')}, the row is "
                             f"{setting}/{config}")  # fmt: skip
    return tuple({**e["timing"], "world_lag_s": e.get("world_lag_s") or 0.0} for e in entries)


def read_row(folder: Path) -> Row:
    path = folder / "row.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a JSON object")
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
    for key, allowed in (("trim", TRIMS), ("position", POSITIONS)):
        if meta[key] not in allowed:
            raise ValueError(f"{path}: {key} {meta[key]!r} is not one of {allowed}")
    if meta.get("mode", "lockstep") not in MODES:
        raise ValueError(f"{path}: mode {meta['mode']!r} is not one of {MODES}")
    scen = meta["scenarios"]
    if not (isinstance(scen, dict) and "path" in scen and "sha256" in scen):
        raise ValueError(f"{path}: scenarios must be {{path, sha256}}")
    if meta["controller"] != "pid" and not isinstance(meta["trained_from"], dict):
        raise ValueError(f"{path}: a learnt row's trained_from must be {{code_version, command}}")
    flights = read_flights(folder / "results.csv", meta["setting"], meta["configuration"])
    timing = ()
    if meta.get("mode") == "realtime":
        timing = read_timing(folder / TIMING, len(flights), meta["setting"], meta["configuration"])
    elif (folder / TIMING).exists():
        raise ValueError(f"{folder / TIMING}: a lockstep row has no wall-clock figures (its row.json has no "
                         '"mode": "realtime")')  # fmt: skip
    return Row(folder.name, meta, aggregate(flights, with_yaw=meta["setting"] == "yaw_on"), timing)


def load_rows(root: Path) -> list[Row]:
    folders = sorted(p.parent for p in (root / "results").glob("*/row.json"))
    folders += sorted(p.parent for p in (root / "results").glob("*/results.csv") if p.parent not in folders)
    return sorted((read_row(f) for f in folders), key=Row.sort_key)


def report_constants() -> dict:
    """PAPER, SETTING_TITLES and CONFIG_NAMES as harness/report.py defines them, read from its source: importing it
    would import numpy, matplotlib and the learner."""
    found = {}
    tree = ast.parse((Path(__file__).resolve().parent / "report.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            name = node.targets[0].id
            if name in ("PAPER", "SETTING_TITLES", "CONFIG_NAMES"):
                found[name] = ast.literal_eval(node.value)
    if "PAPER" not in found:
        raise ValueError("harness/report.py: no PAPER table")
    return found


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def md_cell(text) -> str:
    """Text for a Markdown table cell: a '|' escaped (p(r | z, u)), no line breaks."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _code(text) -> str:
    return f"`{md_cell(text)}`" if text not in (None, "") else "–"


class _Names:
    def __init__(self):
        consts = report_constants()
        self.paper = consts["PAPER"]
        self.configs = {**FALLBACK_CONFIG_NAMES, **consts.get("CONFIG_NAMES", {})}

    def config(self, config: str) -> str:
        return self.configs.get(config, config)

    def paper_cell(self, row: Row) -> str:
        if not row.learnt:
            return "–"
        figures = self.paper.get((row.meta["setting"], row.meta["configuration"]))
        if figures is None:
            return "not flown"
        rate, time_s, position, yaw = figures
        return f"{rate}, {time_s} s, {position} cm" + (f", {yaw} deg" if row.meta["setting"] == "yaw_on" else "")


def _controller(row: Row) -> str:
    return "PID (full mocap state)" if not row.learnt else f"`{row.meta['controller']}`"


def _preset(row: Row) -> str:
    m = row.meta
    extra = m.get("preset_overrides")
    return f"{m['preset']} + `{md_cell(extra)}`" if extra else str(m["preset"])


def _trim(row: Row) -> str:
    m = row.meta
    source = m.get("trim_source")
    return f"{m['trim']} ({source})" if m["trim"] == "auto" and source else str(m["trim"])


def _position(row: Row) -> str:
    return {"measured": "measured (mocap)", "readout": "readout (filter)", "n/a": "n/a"}[row.meta["position"]]


def _scenario_title(scen: dict, root: Path) -> str:
    made = f", drawn by `{md_cell(scen['made_by'])}`" if scen.get("made_by") else ""
    path = root / scen["path"]
    changed = "" if not path.is_file() or sha256(path) == scen["sha256"] else "; the file has changed since"
    return f"`{scen['path']}` (sha256 {scen['sha256'][:12]}{made}{changed})"


HEADER = [
    "# Results",
    "",
    "<!-- Generated by `flyhil results` from results/*/row.json and results.csv. Do not edit by hand: "
    "`flyhil results` rewrites it, and `flyhil results --check` (a test) fails when it is stale. -->",
    "",
    "Generated by `flyhil results` from the committed rows under `results/` (do not edit by hand). Each row is a "
    "folder with the `results.csv` that `flyhil evaluate` wrote and a `row.json` that says what flew: the model and "
    "its provenance, the preset it was trained with, the goal trim, where its relative goal's position came from, "
    "the scenario file, the seed, the command and the commit it ran at.",
    "",
    "The figures are computed as `flyhil evaluate`'s report computes them: the success rate over all the row's "
    "flights; time to success and final errors as mean ± std (the population std) over the successful flights; "
    "wall hits over all flights. *trim*: `auto` is the goal trim (integral action around the policy, not the "
    "paper's), on the position in brackets (the mocap's, or the one the ToF ranges fix); `off` flies without it. "
    "*position source*: where the learnt controller's relative goal takes the drone's position from: `measured`, "
    "the mocap's measurement passed around the filter; `readout`, the filter's own state. A row with trim `off` "
    "flown with `--relative-position readout` is the policy alone, the closest to the paper's method (the LiDAR "
    "configurations have no mocap, so there `--trim off` alone is the policy alone: the two fly the same flights, "
    "and only the one row is kept). The PID flies "
    "on the full mocap state. *paper*: the paper's rate, time, position and orientation figures for that "
    "configuration.",
    "",
]


def _table(rows: list[Row], names: _Names, setting: str, modes: bool = False) -> list[str]:
    """The rows' table; with `modes`, a column saying how each flew (lockstep or real time)."""
    mode_head, mode_rule = ("mode | ", "---|") if modes else ("", "")
    lines = [
        f"| configuration | {mode_head}controller | preset | trim | position source | success | time to success [s] | "
        "final position error [cm] | final yaw error [deg] | wall hits | paper |",
        f"|---|{mode_rule}---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r.stats
        mode = f"{'real time' if r.mode == 'realtime' else 'lockstep'} (`{r.id}`) | " if modes else ""
        lines.append(
            f"| {names.config(r.meta['configuration'])} | {mode}{_controller(r)} | {_preset(r)} | {_trim(r)} | "
            f"{_position(r)} | {s.success} | {s.time_s} | {s.position_cm} | "
            f"{s.yaw_deg if setting == 'yaw_on' else '–'} | {s.wall_hits} | {names.paper_cell(r)} |"
        )
    return lines


def _groups(rows: list[Row]) -> dict[tuple[str, str], list[Row]]:
    """Rows by (scenario file, setting), the nine pairs' file first, in the rows' order."""
    groups: dict[tuple[str, str], list[Row]] = {}
    for r in rows:
        groups.setdefault((r.meta["scenarios"]["path"], r.meta["setting"]), []).append(r)
    main = NINE_PAIRS
    keys = sorted(groups, key=lambda k: (k[0] != main, k[0], _order(SETTING_ORDER, k[1])))
    return {k: groups[k] for k in keys}


def _short(commit) -> str:
    return commit[:10] if commit else "–"


def _seeds(rows: list[Row], path: str) -> str:
    return ", ".join(sorted({str(r.meta["seed"]) for r in rows if r.meta["scenarios"]["path"] == path}))


def _odd(group: list[Row]) -> list[str]:
    odd = [r for r in group if r.stats.disarmed or r.stats.errors]
    lines = [f"- `{r.id}`: {r.stats.disarmed} disarmed, {r.stats.errors} failed with an error" for r in odd]
    return [*lines, ""] if odd else []


def render_results(rows: list[Row], root: Path, ablations: list[CommittedAblation]) -> str:
    names = _Names()
    lines = list(HEADER)
    if not rows:
        lines += ["No rows yet.", ""]
    lockstep = [r for r in rows if r.mode == "lockstep"]
    seen_file = None
    for (path, setting), group in _groups(lockstep).items():
        if path != seen_file:
            seen_file = path
            lines += [f"## {_scenario_title(group[0].meta['scenarios'], root)}, seed {_seeds(lockstep, path)}", ""]
        lines += [f"### {SETTING_NAMES.get(setting, setting)}", ""]
        lines += [*_table(group, names, setting), ""]
        lines += _odd(group)
    lines += render_sweeps(root, names)
    lines += render_ablations(ablations, root, names)
    lines += render_realtime(rows, names, root)
    lines += render_firmware(root)
    lines += [
        "## Provenance",
        "",
        "*model commit*: the last commit that touched the model file when the row was flown (marked where the file "
        "has changed since); *trained from*: the checkpoint's recorded code version and command.",
        "",
        "| row | model file | model commit | trained from | evaluated at | wall time [s] | command |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        m = r.meta
        if r.learnt:
            model = root / m["controller"]
            now = "" if model.is_file() and sha256(model) == m["model_sha256"] else " (file changed since)"
            trained = m["trained_from"]
            trained_cell = f"{_code(trained.get('code_version'))}: {_code(trained.get('command'))}"
            model_cells = f"`{m['controller']}` | {_short(m['model_commit'])}{now} | {trained_cell}"
        else:
            model_cells = "– | – | –"
        lines.append(f"| `{r.id}` | {model_cells} | {_short(m['evaluated_at'])} | {float(m['wall_s']):.0f} | "
                     f"{_code(m['command'])} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def twins(rows: list[Row]) -> list[tuple[Row | None, Row]]:
    """Each real-time row with its lockstep twin (None where no lockstep row flew the same model the same way),
    in the rows' order."""
    lockstep: dict[tuple, Row] = {}
    for r in rows:
        if r.mode == "lockstep":
            lockstep.setdefault(r.twin_key(), r)
    return [(lockstep.get(r.twin_key()), r) for r in rows if r.mode == "realtime"]


# The wall-clock tables' figures: timing.json's keys (the onboard program's, learner/onboard/__main__.py: Timing).
LOOP_FIGURES = (
    ("period_jitter", "loop period jitter [ms]"),
    ("tick_late", "9 ms tick woken late by [ms]"),
    ("step_work", "step work [ms]"),
    ("tof_poll", "ToF ring read [ms]"),
    ("msp_rtt", "MSP round trip [ms]"),
    ("msp_reply", "MSP reply filed after [ms]"),
)
NOT_A_STREAM = ("age_goal",)  # the goal is handed to the loop, not sensed: its age says nothing of the link


def percentiles(timing: tuple[dict, ...], key: str) -> str:
    """'p50 / p99 / max' of one figure over a row's flights: the median of the flights' p50s, the median of their
    p99s, the largest max (timing.json keeps each flight's summary, not its samples)."""
    stats = [t[key] for t in timing if isinstance(t.get(key), dict) and t[key].get("n")]
    if not stats:
        return "–"
    p50 = statistics.median(s["p50"] for s in stats)
    p99 = statistics.median(s["p99"] for s in stats)
    return f"{p50:.1f} / {p99:.1f} / {max(s['max'] for s in stats):.1f}"


def _counts(timing: tuple[dict, ...], key: str, total: str) -> str:
    """'k/n': the flights' sum of a count (overruns, missed ticks) over the sum of their samples of `total`."""
    k = sum(int(t.get(key, 0)) for t in timing)
    n = sum(int((t.get(total) or {}).get("n", 0)) for t in timing)
    return f"{k}/{n} ({100 * k / n:.0f} %)" if n else "–"


def render_wall_clock(realtime: list[Row]) -> list[str]:
    """The figures lockstep hides, from the real-time rows' timing.json: the loop's, then each stream's age."""
    loop_head = " | ".join(label for _, label in LOOP_FIGURES)
    lines = [
        f"| row | {loop_head} | overruns (steps) | ticks a whole tick late | MSP unanswered | world lag max [ms] |",
        "|---|" + "---|" * (len(LOOP_FIGURES) + 4),
    ]
    for r in realtime:
        unanswered = statistics.fmean(float(t.get("msp_unanswered", 0.0)) for t in r.timing) * 100
        lag = max(float(t["world_lag_s"]) for t in r.timing) * 1000
        loop = " | ".join(percentiles(r.timing, k) for k, _ in LOOP_FIGURES)
        over, late = _counts(r.timing, "overruns", "step_work"), _counts(r.timing, "missed_ticks", "tick_late")
        lines.append(f"| `{r.id}` | {loop} | {over} | {late} | {unanswered:.1f} % | {lag:.0f} |")
    streams = sorted({k for r in realtime for t in r.timing for k in t if k.startswith("age_")} - set(NOT_A_STREAM))
    lines += [
        "",
        "Each stream's age at the step's end [ms], p50 / p99 / max: the wall time since the loop filed its newest "
        "sample.",
        "",
        "| row | " + " | ".join(f"`{k[4:]}`" for k in streams) + " |",
        "|---|" + "---|" * len(streams),
    ]
    lines += [f"| `{r.id}` | " + " | ".join(percentiles(r.timing, k) for k in streams) + " |"
              for r in realtime]  # fmt: skip
    return [*lines, ""]


def render_realtime(rows: list[Row], names: _Names, root: Path) -> list[str]:
    """Each real-time row beside its lockstep twin, per scenario file and setting, then the wall-clock tables."""
    pairs = twins(rows)
    if not pairs:
        return []
    lines = [
        "## Lockstep beside real time: the onboard program in its own process",
        "",
        "Each row flown by `flyhil evaluate --realtime` (`python -m learner.onboard`, the program the drone runs, as "
        "its own OS process on the wall clock, reaching the world only through its device endpoints: a pty for the "
        "FC's UART, a UDP port for the mocap, a TCP port for the ToF ring's I2C bus), below its lockstep twin: the "
        "row of the same model, trim, position source, scenario file and seed, flown in lockstep. The same table "
        f"format as above. A reading of the differences: [{REALTIME_NOTE}]({REALTIME_NOTE}).",
        "",
    ]
    realtime = [r for _, r in pairs]
    seen_file = None
    for (path, setting), group in _groups(realtime).items():
        if path != seen_file:
            seen_file = path
            lines += [f"### {_scenario_title(group[0].meta['scenarios'], root)}, seed {_seeds(realtime, path)}", ""]
        twin_of = {id(r): t for t, r in pairs}
        # each twin once, followed by every real-time row of it (a row flown again, under another load, say)
        shown = list({x.id: x for r in group for x in (twin_of[id(r)], r) if x is not None}.values())
        lines += [f"#### {SETTING_NAMES.get(setting, setting)}", "", *_table(shown, names, setting, modes=True), ""]
        alone = [r for r in group if twin_of[id(r)] is None]
        lines += [f"- `{r.id}`: no lockstep row of the same model flown the same way" for r in alone]
        lines += [""] if alone else []
        lines += _odd(shown)
    lines += [
        "### Wall-clock figures",
        "",
        "From each real-time row's `timing.json` (the onboard program's own clock, each flight from arming to its "
        "verdict). p50 / p99 / max: the median over the row's flights of each flight's p50, the median of their "
        "p99s, and the worst single sample. *Loop period jitter*: |step period - 72 ms| between step "
        "boundaries; *tick woken late*: how late each 9 ms sub-action tick's wait returned; *step work*: from the "
        "boundary's wake to the actions chosen (the ToF read, preprocessing, the controller); *ToF ring read*: "
        "the ring's 72 I2C transactions within it; *MSP round trip*: 20 MSP_ATTITUDE requests before the flight, "
        "the reply polled every 0.2 ms; *MSP reply filed after*: a request to the drain that files its reply (the "
        "loop drains once a tick, so 9 ms is on time). *Overruns*: steps whose work ran past the next tick. "
        "*World lag*: how far the world's stepping fell behind the wall clock.",
        "",
    ]
    lines += render_wall_clock(realtime)
    machines = [f"- `{r.id}`: {r.meta['eval_machine']}" for r in realtime
                if r.meta.get("eval_machine")]  # fmt: skip
    if machines:
        lines += ["Flown on:", "", *machines, ""]
    return lines


SWEEP_CONTROLLERS = {"learnt": "goal trim", "learnt_trim_off": "trim off", "learnt_policy_alone": "policy alone",
                     "pid": "PID on the mocap state"}  # fmt: skip


def render_sweeps(root: Path, names: _Names) -> list[str]:
    """Each committed sweep (results/sweeps/<name>/, `flyhil results add-sweep`): per row, scenario file and
    controller, the success rate and final position error as mean ± sd across its training seeds."""
    lines = []
    for record_path in sorted((root / SWEEPS).glob("*/sweep.json")):
        folder = record_path.parent
        meta = json.loads(record_path.read_text(encoding="utf-8"))
        seeds = ", ".join(map(str, meta["seeds"]))
        machine = f" on {meta['machine']}" if meta.get("machine") else ""
        lines += [f"## Across training seeds: `{meta['sweep']}`", "",
                  f"Trained and flown by {_code(meta['command'])} at {_short(meta['trained_at'])}: training seeds "
                  f"{seeds}, each one run of the pipeline of `flyhil reproduce --seed N`; {meta['wall_s']:.0f} s "
                  f"wall time in all{machine}. Each seed's success rate and final position error (the mean over its "
                  "successful flights), shown as mean ± sd (the population sd) across the seeds; the flights are "
                  f"in `{folder.relative_to(root).as_posix()}/`. *goal trim*, *trim off*, *policy alone*: as in the "
                  "tables above.", "",
                  "| configuration | setting | preset | scenarios | controller | success rate [%] | position [cm] "
                  "| per seed: successes, position | wall hits | paper |",
                  "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        runs: dict[str, dict] = {}
        for p in meta["pipelines"]:
            runs.setdefault(p["row"], {"p": p, "seeds": []})["seeds"].append(p["seed"])
        for label, run in runs.items():
            p = run["p"]
            paper = names.paper.get((p["setting"], p["config"]))
            for evaluation in meta["evaluations"]:
                for controller in meta["controllers"]:
                    flights = {seed: read_flights(folder / label / f"seed{seed}" / evaluation["stem"] /
                                                  f"{controller}.csv", p["setting"], p["config"])
                               for seed in run["seeds"]}  # fmt: skip
                    c = across_seeds(flights)
                    theirs = f"{paper[0]}, {paper[2]}" if paper and controller != "pid" else "–"
                    shown = SWEEP_CONTROLLERS.get(controller, controller)
                    lines.append(f"| {names.config(p['config'])} | {SETTING_NAMES.get(p['setting'], p['setting'])} "
                                 f"| {p['preset']} | `{evaluation['path']}` | {shown} "
                                 f"| {c['success_pct']} | {c['position_cm']} | {c['per_seed']} | {c['wall_hits']} "
                                 f"| {theirs} |")  # fmt: skip
        lines += ["", "| seed | model sha256 | chosen round | stage wall times [s] |", "|---|---|---|---|"]
        for p in meta["pipelines"]:
            stages = ", ".join(f"{k} {v:.0f}" for k, v in p["stages_s"].items())
            lines.append(
                f"| {p['row']} seed {p['seed']} | `{p['model_sha256'][:12]}` | {p['chosen_round']} | {stages} |"
            )
        lines.append("")
    return lines


def worth_text(benefit: float, spread: float, decimals: int) -> str:
    """'+30 ± 19': a benefit beside its spread, with no '-0' where it rounds to zero."""
    return f"{benefit:+z.{decimals}f} ± {spread:.{decimals}f}"


def split_row(line: str) -> list[str]:
    """A Markdown table line's cells, the first and last empty; an escaped '|' stays in its cell."""
    return re.split(r"(?<!\\)\|", line)


def departures_table(lines: list[str]) -> tuple[int | None, list[int]]:
    """Where LEARNER_DOC's departures table is: its header line's index and its rows' (None, [] without one)."""
    section, head, rows = False, None, []
    for i, line in enumerate(lines):
        if line.startswith("## "):
            section = line == DEPARTURES
        elif head is None and section and line.startswith("| departure "):
            head = i
        elif head is not None and i > head + 1:  # past the separator
            if not line.startswith("| "):
                break
            rows.append(i)
    return head, rows


def departure_rows(text: str) -> list[tuple[str, tuple[str, ...]]]:
    """The departures table's rows: each one's name (its first column) and the config keys it names (its last;
    none for a flight-time row)."""
    lines = text.split("\n")
    return [_name_and_keys(split_row(lines[i])) for i in departures_table(lines)[1]]


def _name_and_keys(cells: list[str]) -> tuple[str, tuple[str, ...]]:
    """A departures-table row's name (its first cell, unescaped) and the config keys of its last cell."""
    return cells[1].strip().replace("\\|", "|"), tuple(re.findall(r"`([\w.]+)`", cells[-2]))


@dataclass(frozen=True)
class CommittedAblation:
    """A committed ablation folder: its file's row and protocol, how many cells are done, each variant's worth."""

    folder: Path
    config: str
    yaw: str
    protocol: str
    seeds: tuple[int, ...]
    done: int
    cells: int
    worth: tuple[dict, ...]  # worth.csv's rows (harness/ablate.py, write_worth)

    def title(self, names: _Names) -> str:
        return (
            f"{names.config(self.config)} ({SETTING_NAMES.get(f'yaw_{self.yaw}', self.yaw).lower()}, {self.protocol})"
        )


def load_ablations(root: Path) -> list[CommittedAblation]:
    """Every committed ablation that has its worth.csv, in the folders' order."""
    import tomllib

    found = []
    for worth in sorted((root / ABLATIONS).glob("*/worth.csv")):
        folder = worth.parent
        try:
            spec = ABLATION_DEFAULTS | tomllib.loads((folder / "ablation.toml").read_text(encoding="utf-8"))
            with (folder / "table.csv").open(newline="", encoding="utf-8") as fh:
                seeds = [r["seeds"].split("/") for r in csv.DictReader(fh)]
            with worth.open(newline="", encoding="utf-8") as fh:
                rows = tuple(csv.DictReader(fh))
            done, cells = sum(int(d) for d, _ in seeds), sum(int(n) for _, n in seeds)
            found.append(CommittedAblation(folder, spec["config"], spec["yaw"], spec["protocol"],
                                           tuple(spec["seeds"]), done, cells, rows))  # fmt: skip
        except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError) as e:
            raise ValueError(f"{folder}: not a committed ablation (`flyhil ablate --export`): {e}") from None
    return found


def _worth(r: dict, key: str) -> str:
    """'+30 ± 19 points (helps)': one measure of a worth.csv row."""
    if r[f"{key}_reading"] in (MOOT, PENDING):
        return r[f"{key}_reading"]
    benefit, spread = float(r[f"{key}_benefit"]), float(r[f"{key}_spread"])
    if not math.isfinite(benefit):
        return "–"
    _, _, unit, d = next(m for m in MEASURES if m[0] == key)
    return f"{worth_text(benefit, spread, d)} {unit} ({r[f'{key}_reading']})"


def render_ablations(found: list[CommittedAblation], root: Path, names: _Names) -> list[str]:
    """What each departure from the paper is worth, from each committed ablation (`flyhil ablate`): its benefit
    in success and in final position error, beside the spread across training seeds."""
    if not found:
        return []
    lines = ["## Which departures from the paper matter: `flyhil ablate`", "",
             "Each ablation trains a base preset with one departure of docs/learner.md's table removed (from the "
             "`default` preset) or added (to the `paper` preset), with each of its training seeds, and flies each "
             "controller by its policy alone (no goal trim, no measured position). A departure's benefit is the "
             "difference of the seed means, positive where the departure is better (success in points, final "
             "position error in cm), read against the spread across seeds, sqrt(sd_base² + sd_variant²): helps or "
             "hurts beyond it, or within it. Each folder's `table.md` has every figure, the protocol and the "
             "compute.", ""]  # fmt: skip
    for ab in found:
        where = ab.folder.relative_to(root).as_posix()
        lines += [f"### {ab.title(names)}", "",
                  f"[`{where}/table.md`]({where}/table.md): protocol `{ab.protocol}`, training seeds "
                  f"{', '.join(map(str, ab.seeds))}; {ab.done} of {ab.cells} cells done.", "",
                  "| variant | against | seeds | success | final position error |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for r in ab.worth:
            lines.append(f"| {md_cell(r['variant'])} | {r['against']} | {r['seeds']} | {_worth(r, 'success')} "
                         f"| {_worth(r, 'error')} |")  # fmt: skip
        lines.append("")
    return lines


def measured_cell(departure: str, found: list[CommittedAblation], names: _Names) -> str:
    """The departures table's MEASURED cell of a row: its benefit in each committed ablation that varied it."""
    parts = []
    for ab in found:
        for r in ab.worth:
            group = r.get("with", "").split("; ") if r.get("with") else []
            if r["departure"] == departure:  # the row's own variant, with those it carries
                what = f"{ab.title(names)} {DIRECTION_WORDS.get(r['direction'], 'changed')}"
                what += f" together with {r['with']}" if group else ""
            elif not r["departure"] and departure in group and r["direction"] in DIRECTION_WORDS:
                what = (f"{ab.title(names)} {DIRECTION_WORDS[r['direction']]} at once with {len(group) - 1} other "
                        f"departures (`{r['name']}`)")  # fmt: skip
            else:
                continue
            n = int(r["seeds"])
            if r["success_reading"] in (MOOT, PENDING):
                parts.append(f"{what}: {r['success_reading']}")
            else:
                parts.append(f"{what}, {n} seed{'s' * (n != 1)}: success {_worth(r, 'success')}, position "
                             f"{_worth(r, 'error')}")  # fmt: skip
    return "; ".join(parts) or "not ablated"


FLIGHT_TIME = "a flight-time option: the ablations fly the policy alone"


def learner_doc(root: Path, found: list[CommittedAblation]) -> str | None:
    """docs/learner.md with its departures table's MEASURED column written from the committed ablations (None
    where the file, the table or the column is missing). A departure of a worth.csv that no row names is an
    error: the row was renamed since the ablation was tabled."""
    path = root / LEARNER_DOC
    if not path.is_file():
        return None
    lines = path.read_text(encoding="utf-8").split("\n")
    head, rows = departures_table(lines)
    heads = [c.strip() for c in split_row(lines[head])] if head is not None else []
    if MEASURED not in heads:
        return None
    column, names, seen = heads.index(MEASURED), _Names(), set()
    for i in rows:
        cells = split_row(lines[i])
        name, keys = _name_and_keys(cells)
        seen.add(name)
        cells[column] = f" {md_cell(measured_cell(name, found, names) if keys else FLIGHT_TIME)} "
        lines[i] = "|".join(cells)
    for ab in found:
        if unknown := sorted({r["departure"] for r in ab.worth if r["departure"]} - seen):
            raise ValueError(f"{ab.folder}/worth.csv: departures {unknown} are no row of {LEARNER_DOC}'s table: "
                             "run `flyhil ablate --table-only` on the ablation again")  # fmt: skip
    return "\n".join(lines)


SITL_PAIRS = "docs/experiments/sitl/pairs.csv"  # written by docs/experiments/sitl_pairs.py


def render_firmware(root: Path) -> list[str]:
    """The committed controllers on Betaflight 3.5.7's SITL beside the emulated FC, from the flights that
    docs/experiments/sitl_pairs.py recorded (the SITL binary is the user's own build, so nothing else can)."""
    path = root / SITL_PAIRS
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    lines = [
        "## The real firmware: Betaflight 3.5.7 SITL in lockstep",
        "",
        f"The nine pairs of `scenarios/fly_to_marker.toml`, yaw disabled, MocapVel, seed 0, with the goal trim; "
        f"the same flights on the emulated FC and on the firmware (`{SITL_PAIRS}`, made by "
        "`FLYHIL_SITL=... python docs/experiments/sitl_pairs.py`; docs/experiments/sitl.md and docs/sitl.md).",
        "",
        "| controller | flight controller | success | time to success [s] | final position error [cm] |",
        "|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str], list[Flight]] = {}
    for r in rows:
        flight = Flight(_bool(r["success"], str(path)), float(r["time_to_success_s"]),
                        float(r["final_position_error_cm"]), math.nan, False, _bool(r["disarmed"], str(path)),
                        r["error"])  # fmt: skip
        groups.setdefault((r["controller"], r["backend"]), []).append(flight)
    for (controller, backend), flights in groups.items():
        st = aggregate(flights, with_yaw=False)
        name = "PID (full mocap state)" if controller == "pid" else f"`{controller}`"
        fc = "Betaflight 3.5.7 SITL" if backend == "sitl" else "emulated"
        lines.append(f"| {name} | {fc} | {st.success} | {st.time_s} | {st.position_cm} |")
    return [*lines, ""]


def render_readme_block(rows: list[Row], root: Path) -> str:
    """The README's headline table on the nine pairs: per setting and configuration, the committed controller
    with its goal trim and its policy alone, beside the paper; the PID once per setting."""
    names = _Names()
    nine = [r for r in rows if r.meta["scenarios"]["path"] == NINE_PAIRS and r.mode == "lockstep"]
    lines = [
        BEGIN,
        "<!-- generated by `flyhil results` from results/; do not edit by hand -->",
        "",
        "Success and final position error [cm] on the paper's nine pairs, of the models `flyhil reproduce` "
        "trained with the `default` preset: *goal trim*: trim on, the relative goal from the measured position "
        "(mocap, or for the LiDAR rows the ToF fix); *policy alone*: no trim, no measured position. *Paper "
        "preset*: a model trained with `--preset paper`, the paper's method, flown by its policy alone.",
        "",
        "| setting | configuration | model | goal trim | policy alone | paper preset | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    cell = lambda r: f"{r.stats.successes}/{r.stats.flights}, {r.stats.position_cm}" if r else "–"  # noqa: E731
    rows_of: dict[tuple[str, str], dict[int, Row]] = {}
    paper_rows: dict[tuple[str, str], Row] = {}
    for r in sorted(nine, key=Row.sort_key):
        key = (r.meta["setting"], r.meta["configuration"])
        if r.learnt and r.meta["preset"] == "paper":
            if r.variant == 2:
                paper_rows[key] = r
        elif r.learnt:
            rows_of.setdefault(key, {})[r.variant] = r
    for key, by_variant in rows_of.items():
        first = next(iter(by_variant.values()))
        paper = names.paper.get(key)
        lines.append(
            f"| {SETTING_NAMES.get(key[0], key[0]).lower()} | {names.config(key[1])} | `{first.meta['controller']}` "
            f"| {cell(by_variant.get(0))} | {cell(by_variant.get(2))} | {cell(paper_rows.get(key))} "
            f"| {f'{paper[0]}, {paper[2]}' if paper else '–'} |"
        )
    for r in (r for r in nine if not r.learnt and r.meta["configuration"] == "mocapvel"):
        lines.append(f"| {SETTING_NAMES.get(r.meta['setting'], r.meta['setting']).lower()} | all | PID on the mocap "
                     f"state | {cell(r)} | | | |")  # fmt: skip
    lines.append(END)
    return "\n".join(lines)


def readme_with_block(text: str, block: str) -> str | None:
    """The README with its results block replaced, or None where it has no (well-ordered) markers."""
    start, stop = text.find(BEGIN), text.find(END)
    if start < 0 or stop < start:
        return None
    return text[:start] + block + text[stop + len(END) :]


def generate(root: Path = ROOT) -> dict[Path, str]:
    """What `flyhil results` writes: {path: text}, RESULTS.md, README.md where it has the markers, and
    docs/learner.md's measured column where it has one."""
    rows = load_rows(root)
    ablations = load_ablations(root)  # read once: RESULTS.md and docs/learner.md both quote them
    out = {root / RESULTS_MD: render_results(rows, root, ablations)}
    readme = root / README
    if readme.is_file():
        new = readme_with_block(readme.read_text(encoding="utf-8"), render_readme_block(rows, root))
        if new is not None:
            out[readme] = new
    if (doc := learner_doc(root, ablations)) is not None:
        out[root / LEARNER_DOC] = doc
    return out


def atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _differs(path: Path, text: str) -> bool:
    return not path.is_file() or path.read_text(encoding="utf-8") != text


def stale(root: Path = ROOT) -> list[Path]:
    """The files that differ from what `flyhil results` would write."""
    return [p for p, text in generate(root).items() if _differs(p, text)]


def write(root: Path = ROOT) -> list[Path]:
    """Write the files that differ from what they should be; return them."""
    changed = [(p, text) for p, text in generate(root).items() if _differs(p, text)]
    for p, text in changed:
        atomic_write_text(p, text)
    return [p for p, _ in changed]


# `flyhil results add`: a row from a folder that `flyhil evaluate` wrote. What flew is read from the report's
# command line, the model's checkpoint and the checkout the evaluation flew from; only this path imports the
# learner (and torch), so `flyhil --help` and the generator above stay light.

REPORT_COMMAND = re.compile(r"^Command: `(.*)` \((\d+) s wall time\)", re.M)
ROW_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
SCENARIO_COPIES = Path("results") / "scenarios"  # where a scenario file from outside the checkout is copied
# What `flyhil results` itself writes, and so may differ from HEAD without the code that flew being dirty.
GENERATED = ("results/", RESULTS_MD, README)


def _git(repo: Path, *args: str, strip: bool = True) -> str:
    try:
        out = subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise ValueError("git: not found") from None
    except subprocess.CalledProcessError as e:
        why = (e.stderr.strip().splitlines() or ["failed"])[-1]
        raise ValueError(f"git {' '.join(args)} in {repo}: {why}") from None
    return out.stdout.strip() if strip else out.stdout


def _inside(path: Path, folder: Path) -> Path | None:
    """path relative to folder, or None where it is outside it."""
    try:
        return path.resolve().relative_to(folder.resolve())
    except ValueError:
        return None


def code_commit(code: Path, allow: tuple[Path, ...] = ()) -> str:
    """HEAD of the checkout whose code flew the rows; an error where that checkout is dirty (a tracked file changed,
    or an untracked one that is not ignored), leaving out what `flyhil results` writes and the `allow`ed folders
    (the evaluation folders)."""
    top = Path(_git(code, "rev-parse", "--show-toplevel"))
    skip = [r.as_posix() + "/" for r in (_inside(a, top) for a in allow) if r is not None and r.parts]
    dirty = []
    entries = iter(_git(code, "status", "--porcelain", "-z", "--untracked-files=all", strip=False).split("\0"))
    for entry in entries:
        if not entry:
            continue
        path = entry[3:]
        if entry[0] in "RC":  # a rename or copy: its source path follows
            next(entries, None)
        if not any(path == g or (g.endswith("/") and path.startswith(g)) for g in GENERATED + tuple(skip)):
            dirty.append(path)
    if dirty:
        more = f" and {len(dirty) - 1} more" if len(dirty) > 1 else ""
        raise ValueError(f"{top} is dirty ({dirty[0]}{more}): the figures must come from a commit; commit, then "
                         "fly again")  # fmt: skip
    return _git(code, "rev-parse", "HEAD")


def read_report(folder: Path) -> tuple[str, int]:
    """The command and the flights' wall time [s] from the report.md that `flyhil evaluate` wrote in folder."""
    report = folder / "report.md"
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    if not report.is_file():
        raise ValueError(f"{report}: missing (not a folder that flyhil evaluate wrote)")
    found = REPORT_COMMAND.search(report.read_text(encoding="utf-8"))
    if not found:
        raise ValueError(f"{report}: no 'Command: `...` (N s wall time)' line")
    return found.group(1), int(found.group(2))


def parse_evaluate(command: str, where: Path) -> argparse.Namespace:
    """The options of a `flyhil evaluate` command line, as flyhil evaluate's own parser reads them (its
    defaults included; --workers None where the command does not give it: the default is the flying machine's
    core count)."""
    from harness.commands import evaluate

    tokens = shlex.split(command)
    if "evaluate" not in tokens:
        raise ValueError(f"{where}: {command!r} is not a flyhil evaluate command")
    parser = argparse.ArgumentParser(prog="flyhil", add_help=False)
    sub = parser.add_subparsers(dest="command")
    evaluate.add_parser(sub)
    sub.choices["evaluate"].set_defaults(workers=None)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            args = parser.parse_args(["evaluate", *tokens[tokens.index("evaluate") + 1 :]])
    except SystemExit:
        why = (err.getvalue().strip().splitlines() or ["does not parse"])[-1]
        raise ValueError(f"{where}: its command does not parse as flyhil evaluate's ({why})") from None
    if args.policy_alone:  # as flyhil evaluate reads it (harness/commands/evaluate.py's configs_of)
        args.trim, args.relative_position = "off", "readout"
    return args


# What a `flyhil sweep` stage records as its command (harness/sweep.py's `rows`).
SWEEP_COMMAND = re.compile(r"flyhil sweep (\S+) \(row ([\w.-]+), seed (\d+)\)")
NEUTRAL = {"--scenarios": NINE_PAIRS}  # reproduce's own default, given or not


def preset_of(command: str, code: Path | None = None, commit: str | None = None) -> tuple[str, str | None]:
    """The preset a `flyhil reproduce` (or train) command trained with (--preset P, else "default"), and its other
    options beyond --config, --yaw, --out and --workers, which change no training (None where there are none).
    A sweep's training names its sweep file and row: their preset, `set` items, [pipeline] and seed, as reproduce's
    options, from the file as it was at `commit` in checkout `code`."""
    sweep = SWEEP_COMMAND.fullmatch(command)
    if sweep:
        return _sweep_preset(*sweep.groups(), code, commit)
    tokens = shlex.split(command)[2:]
    preset, extra, i = "default", [], 0
    while i < len(tokens):
        name, eq, value = tokens[i].partition("=")
        if not eq:
            value = tokens[i + 1] if i + 1 < len(tokens) else ""
        if name in ("--config", "--yaw", "--out", "--preset", "--workers") or NEUTRAL.get(name) == value:
            preset = value if name == "--preset" else preset
            i += 1 if eq else 2
            continue
        extra.append(tokens[i])
        i += 1
    return preset, shlex.join(extra) or None


def _sweep_preset(path: str, label: str, seed: str, code: Path | None, commit: str | None) -> tuple[str, str | None]:
    from harness.sweep import load_sweep

    if code is None or not commit:
        raise ValueError(f"trained by flyhil sweep {path}: its commit is needed to read the sweep file")
    sweep = load_sweep(Path(path), _git(code, "show", f"{commit}:{path}", strip=False))
    rows = [r for r in sweep.rows if r.label == label]
    if not rows:
        raise ValueError(f"{path} at {commit[:10]}: no row {label!r}, which trained the model")
    row = rows[0]
    extra = [tok for item in (*sweep.set, *row.set) for tok in ("--set", item)]
    for key, value in (sweep.pipeline or {}).items():
        flag = key.replace("_", "-")
        extra += [f"--{flag}" if value else f"--no-{flag}"] if isinstance(value, bool) else [f"--{flag}", str(value)]
    extra += ["--seed", seed] if int(seed) else []
    return row.preset or sweep.preset, shlex.join(extra) or None


@dataclass(frozen=True)
class NewRow:
    """A row ready to write: its row.json, the results.csv it copies, and a scenario file to copy (or None)."""

    id: str
    meta: dict
    csv: Path
    scenario_copy: tuple[Path, Path] | None  # (from, to under the destination)
    timing: Path | None = None  # a real-time row's timing.json


def _model_fields(model: str, code: Path, args: argparse.Namespace, where: Path) -> dict:
    from harness.tof.layout import load_layout
    from learner.model.checkpoint import load_parts
    from learner.onboard.controller import load_controller
    from learner.onboard.slot import TrimConfig

    path = Path(model) if Path(model).is_absolute() else code / model
    rel = _inside(path, code)
    if rel is None:
        raise ValueError(f"{where}: --controller {model}: not a file of {code} (a row's model must be committed)")
    if not path.is_file():
        raise ValueError(f"{where}: --controller {model}: no such file in {code}")
    commit = _git(code, "log", "-1", "--format=%H", "--", rel.as_posix())
    if not commit:
        raise ValueError(f"{where}: --controller {model}: never committed in {code}")
    provenance = load_parts(path).provenance
    if not provenance.get("command"):
        raise ValueError(f"{where}: {model} has no provenance (not published by flyhil reproduce)")
    try:
        ctrl = load_controller(path, seed=args.seed, trim=TrimConfig(source=args.trim,
                               relative_position=args.relative_position), tof_layout=load_layout())  # fmt: skip
    except ValueError as e:
        raise ValueError(f"{where}: {model}: {e}") from None
    preset, extra = preset_of(provenance["command"], code, provenance.get("code_version"))
    fields = {
        "controller": rel.as_posix(),
        "model_sha256": sha256(path),
        "model_commit": commit,
        "trained_from": {"code_version": provenance.get("code_version"), "command": provenance["command"]},
        "preset": preset,
        "trim": args.trim,
        "trim_source": None if args.trim == "off" else ctrl.trim_source,
        "relative_position": args.relative_position,
        "position": "measured" if ctrl.relative_position == "mocap" else "readout",
    }
    if extra:
        fields["preset_overrides"] = extra
    return fields


PID_FIELDS = {"controller": "pid", "model_sha256": None, "model_commit": None, "trained_from": None, "preset": "n/a",
              "trim": "n/a", "trim_source": None, "relative_position": None, "position": "n/a"}  # fmt: skip


def _scenario(given: str, code: Path, dest: Path, made_by: str | None, where: Path):
    """The row's scenarios field, and the copy to make: a file that the destination checkout holds at the same
    path with the same content is recorded by that path; any other is copied to results/scenarios/ (unless a file
    there has its content already)."""
    path = Path(given) if Path(given).is_absolute() else code / given
    if not path.is_file():
        raise ValueError(f"{where}: --scenarios {given}: no such file")
    digest = sha256(path)
    rel = _inside(path, code) or _inside(path, dest)
    copy = None
    if rel is None or not (dest / rel).is_file() or sha256(dest / rel) != digest:
        copies = sorted((dest / SCENARIO_COPIES).glob("*")) if (dest / SCENARIO_COPIES).is_dir() else []
        same = [p for p in copies if p.is_file() and sha256(p) == digest]  # copied before, maybe by another name
        rel = same[0].relative_to(dest) if same else SCENARIO_COPIES / path.name
        there = dest / rel
        if there.is_file() and sha256(there) != digest:
            raise ValueError(f"{where}: --scenarios {given}: {there} exists with other content")
        copy = None if there.is_file() else (path, there)
    field = {"path": rel.as_posix(), "sha256": digest}
    if made_by:
        field["made_by"] = made_by
    return field, copy


def build_row(folder: Path, row_id: str, code: Path, dest: Path, evaluated_at: str, made_by: str | None = None,
              eval_machine: str | None = None, workers: int | None = None) -> NewRow:  # fmt: skip
    """The row of the evaluation in folder, flown by the code of checkout `code` at commit `evaluated_at`."""
    if not ROW_ID.fullmatch(row_id) or row_id == SCENARIO_COPIES.name:
        raise ValueError(f"row id {row_id!r}: letters, digits, '.', '_' and '-' (and not {SCENARIO_COPIES.name!r})")
    command, flights_wall = read_report(folder)
    where = folder / "report.md"
    args = parse_evaluate(command, where)
    if args.realtime:
        args.workers = 1  # flyhil evaluate --realtime flies one flight at a time, whatever --workers says
    configs = [c.strip() for c in args.config.split(",") if c.strip()]
    settings = [s.strip() for s in args.setting.split(",") if s.strip()]
    if len(configs) != 1 or len(settings) != 1 or settings == ["all"]:
        raise ValueError(f"{where}: a row is one configuration and one setting; it flew --config {args.config} "
                         f"--setting {args.setting}")  # fmt: skip
    if workers is not None and args.workers is not None and workers != args.workers:
        raise ValueError(f"{where}: --workers {workers}, but it flew with --workers {args.workers}")
    flights = folder / "results.csv"
    flown_flights = read_flights(flights, settings[0], configs[0])
    timing = folder / TIMING if args.realtime else None
    if timing is not None:
        read_timing(timing, len(flown_flights), settings[0], configs[0])
    elif (folder / TIMING).exists():
        raise ValueError(f"{folder / TIMING}: wall-clock figures, but {where}'s command flew in lockstep")
    with flights.open(newline="") as fh:
        flown = {r.get("controller") for r in csv.DictReader(fh)}
    if flown != {args.controller}:
        raise ValueError(f"{flights}: flights of {sorted(map(str, flown))}, its command flew {args.controller}")
    meta = {"configuration": configs[0], "setting": settings[0]}
    meta |= PID_FIELDS if args.controller == "pid" else _model_fields(args.controller, code, args, where)
    scenarios, copy = _scenario(args.scenarios, code, dest, made_by, where)
    meta |= {"scenarios": scenarios, "seed": args.seed, "command": command, "evaluated_at": evaluated_at,
             "wall_s": float(flights_wall), "flights_wall_s": flights_wall,
             "workers": args.workers if args.workers is not None else workers}  # fmt: skip
    if args.realtime:
        meta["mode"] = "realtime"
    if eval_machine:
        meta["eval_machine"] = eval_machine
    return NewRow(row_id, meta, flights, copy, timing)


def _atomic_copy(src: Path, dst: Path) -> None:
    fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp")
    os.close(fd)
    try:
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def add_rows(folders: list[tuple[Path, str]], dest: Path = ROOT, code: Path = ROOT, replace: bool = False,
             made_by: str | None = None, eval_machine: str | None = None,
             workers: int | None = None) -> list[Path]:  # fmt: skip
    """Write results/<id>/{results.csv,row.json} in dest for each (evaluation folder, row id); every row is
    built (and checked) before any is written. The rows' code is checkout `code`, which must be clean."""
    for folder, _ in folders:
        read_report(folder)  # not an evaluation folder: say so first
    ids = [row_id for _, row_id in folders]
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise ValueError(f"row id(s) {', '.join(twice)} given twice")
    for row_id in ids:
        if (dest / "results" / row_id).exists() and not replace:
            raise ValueError(f"{dest / 'results' / row_id} exists: --replace to re-make it")
    evaluated_at = code_commit(code, allow=tuple(f for f, _ in folders))
    rows = [build_row(f, i, code, dest, evaluated_at, made_by, eval_machine, workers) for f, i in folders]
    written = []
    for row in rows:
        if row.scenario_copy and not row.scenario_copy[1].is_file():
            row.scenario_copy[1].parent.mkdir(parents=True, exist_ok=True)
            _atomic_copy(*row.scenario_copy)
        folder = dest / "results" / row.id
        folder.mkdir(parents=True, exist_ok=True)
        _atomic_copy(row.csv, folder / "results.csv")
        if row.timing is not None:
            _atomic_copy(row.timing, folder / TIMING)
        else:  # a lockstep row replacing a real-time one
            (folder / TIMING).unlink(missing_ok=True)
        atomic_write_text(folder / "row.json", json.dumps(row.meta, indent=2) + "\n")
        read_row(folder)
        written.append(folder)
    return written


# `flyhil results add-sweep`: a finished sweep's flights, kept per seed, so that RESULTS.md shows its table across
# the training seeds. results/sweeps/<name>/sweep.json says what ran (the sweep file, the commit, the wall time, each
# seed's model and stage times); <row>/seed<N>/<scenario file's stem>/<controller>.csv are the flights.


def add_sweep(out: Path, name: str | None = None, dest: Path = ROOT, code: Path = ROOT, replace: bool = False,
              machine: str | None = None) -> Path:  # fmt: skip
    """Write results/sweeps/<name>/ in dest from the folder `out` that `flyhil sweep` wrote, once it finished.
    Every file is read and checked before any is written; the sweep's commit must be clean and in code's history."""
    from harness.pipeline import VARIANTS, Stages, eval_dir, model_path
    from harness.sweep import load_sweep, rows

    record_path = out / "sweep.json"
    if not record_path.is_file():
        raise ValueError(f"{out}: no sweep.json: not a folder that flyhil sweep wrote")
    if not (out / "table.csv").is_file():
        raise ValueError(f"{out}: no table.csv: the sweep has not finished; run it again to finish it")
    record = json.loads(record_path.read_text())
    name = name or out.resolve().name
    if not ROW_ID.fullmatch(name):
        raise ValueError(f"sweep name {name!r}: letters, digits, '.', '_' and '-' only")
    folder = dest / SWEEPS / name
    if folder.exists() and not replace:
        raise ValueError(f"{folder} exists: --replace to re-make it")
    commits = {run["code_version"] for run in record["runs"]}
    if len(commits) != 1 or any(c.endswith("+dirty") or c == "unknown" for c in commits):
        raise ValueError(f"{record_path}: ran at {sorted(commits)}: a sweep must run, and resume, at one clean commit")
    (commit,) = commits
    _git(code, "cat-file", "-e", f"{commit}^{{commit}}")
    path = Path(record["sweep"])
    sweep = load_sweep(path, record["text"])
    cores = record["runs"][-1]["cores"]
    graph = rows(sweep, path, out, cores)
    files: dict[Path, Path] = {}
    pipelines = []
    for r in sweep.rows:
        for seed in sweep.seeds:
            row = graph[r.label, seed][0]
            model = model_path(row)
            if not model.is_file():
                raise ValueError(f"{model}: missing: the sweep has not finished")
            selection = row.out / "selection.json"
            pipelines.append({"row": r.label, "config": r.config, "setting": f"yaw_{r.yaw}", "preset": row.preset,
                              "seed": seed, "model_sha256": sha256(model),
                              "chosen_round": json.loads(selection.read_text())["chosen"] if selection.is_file()
                              else None, "stages_s": Stages(row.out / "stages.json").done})  # fmt: skip
            for k, evaluation in enumerate(sweep.evaluations):
                for variant, *_ in VARIANTS:
                    src = eval_dir(row, k, variant) / "results.csv"
                    read_flights(src, f"yaw_{r.yaw}", r.config)
                    files[src] = Path(r.label, f"seed{seed}", Path(evaluation).stem, f"{variant}.csv")
    evaluations = []
    for e in sweep.evaluations:
        inside = _inside(Path(e), code)
        if inside is None or not (code / inside).is_file():
            raise ValueError(f"{e}: the sweep's scenario files must be in the checkout (copy it to {SCENARIO_COPIES})")
        evaluations.append({"stem": Path(e).stem, "path": inside.as_posix(), "sha256": sha256(code / inside)})
    meta = {"sweep": path.as_posix(), "text": record["text"],
            "command": f"flyhil sweep {path.as_posix()} --cpus {cores}", "trained_at": commit,
            "wall_s": round(sum(run["wall_s"] for run in record["runs"]), 1),
            "runs": record["runs"], "machine": machine, "seeds": list(sweep.seeds), "evaluations": evaluations,
            "controllers": [v for v, *_ in VARIANTS], "pipelines": pipelines}  # fmt: skip
    folder.parent.mkdir(parents=True, exist_ok=True)
    new = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{name}."))
    try:  # written whole beside the old one, then swapped in: a kill leaves one or the other
        for src, dst in files.items():
            (new / dst).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, new / dst)
        (new / "sweep.json").write_text(json.dumps(meta, indent=2) + "\n")
        if folder.exists():
            old = folder.with_name(f".{name}.old")
            os.replace(folder, old)
            os.replace(new, folder)
            shutil.rmtree(old)
        else:
            os.replace(new, folder)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    return folder
