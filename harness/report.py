"""The result report of a scenario run: report.md with the paper's table and figures, results.csv, recordings.

The table is laid out as the paper's "Fly to Marker: Quantitative Results": per setting and configuration,
the success rate, the time to success (mean and std) and the final position and orientation errors (mean and
std, over the successful flights). The error-over-time figure shows the successful flights' errors with mean
and std shading; the quiver figure shows the controller's roll and pitch commands over the cage, seen from
above, for one goal (the controller probed hovering still at each grid point).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from harness.cage import CageConfig
from harness.evaluate import FlightResult
from harness.scenarios import Scenario
from harness.tof.model import Scene, TofModelConfig
from learner.onboard.control import ControlLimits
from learner.onboard.devices import layout_path
from learner.onboard.drivers.mocap_receiver import MocapSample
from learner.onboard.loop import LoopConfig, StepAssembly
from learner.onboard.slot import TrimConfig, make_controller
from learner.onboard.streams import config_streams
from learner.onboard.tof_layout import read_layout
from learner.timing import STEP_S, SUB_ACTIONS, SUB_STEP_S

matplotlib.use("Agg")  # files only, no screen

# The paper's table (its "Fly to Marker: Quantitative Results"), for the report to set beside.
PAPER = {
    ("yaw_on", "mocapvel"): ("100%", "6.1 ± 2.81", "4.41 ± 1.74", "6.88 ± 2.80"),
    ("yaw_on", "mocap"): ("67%", "10.5 ± 4.59", "5.15 ± 2.41", "7.75 ± 3.73"),
    ("yaw_off", "mocapvel"): ("100%", "2.5 ± 0.32", "6.17 ± 2.48", "–"),
    ("yaw_off", "mocap"): ("100%", "7.6 ± 3.22", "6.53 ± 3.30", "–"),
    ("yaw_off", "lidarvel"): ("44%", "17.2 ± 6.68", "7.29 ± 1.52", "–"),
}
SETTING_TITLES = {"yaw_on": "Yaw Active", "yaw_off": "Disabled Yaw / Fixed z-Orientation"}
CONFIG_NAMES = {"mocapvel": "MocapVel", "mocap": "Mocap", "lidarvel": "LiDARVel", "lidar": "LiDAR"}


def _mean_std(values: list[float], digits: int = 2) -> str:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return "–"
    return f"{np.mean(v):.{digits}f} ± {np.std(v):.{digits}f}"


def write_csv(results: list[FlightResult], path: Path) -> None:
    rows = [r.row() for r in results]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def is_baseline(controller: str) -> bool:
    """The PID (and its exploration mode): flies on the mocap measurement in every configuration, unlike the
    paper's learnt controllers, which see only their configuration's streams."""
    return controller in ("pid", "explore")


def row_label(config: str, controller: str = "") -> str:
    name = CONFIG_NAMES.get(config, config)
    return f"PID on the mocap ({name} drone)" if is_baseline(controller) else name


def table(results: list[FlightResult], settings: list[str], configs: list[str], controller: str = "") -> str:
    """The paper's table; `controller` 'pid' labels the rows as the PID's and the paper's column as the paper's
    learnt controller's, which is all the paper reports (it has no PID row)."""
    paper_head = ("Paper's learnt controller, not a PID (rate, time, position, orientation)" if is_baseline(controller)
                  else "Paper (rate, time, position, orientation)")  # fmt: skip
    lines = []
    for setting in settings:
        lines += [f"**{SETTING_TITLES.get(setting, setting)}**", "",
                  f"| Configuration | Success rate | Time [s] | Position [cm] | Orientation [deg] | {paper_head} | "
                  "Wall hits | Disarmed | Failed with an error |",
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for config in configs:
            rs = [r for r in results if r.setting == setting and r.config == config]
            if not rs:
                continue
            ok = [r for r in rs if r.success]
            yaw = _mean_std([r.final_yaw_error_deg for r in ok]) if setting == "yaw_on" else "–"
            paper = ", ".join(PAPER.get((setting, config), ("not flown",)))
            time_s = _mean_std([r.time_to_success_s for r in ok])
            position_cm = _mean_std([r.final_position_error_cm for r in ok])
            lines.append(
                f"| {row_label(config, controller)} | {100 * len(ok) / len(rs):.0f}% ({len(ok)}/{len(rs)}) | "
                f"{time_s} | {position_cm} | {yaw} | {paper} | {sum(r.hit_wall for r in rs)} | "
                f"{sum(r.disarmed for r in rs)} | {sum(bool(r.error) for r in rs)} |"
            )
        lines.append("")
    return "\n".join(lines)


def error_over_time(results: list[FlightResult], settings: list[str], configs: list[str], path: Path, limit_s: float):
    fig, axes = plt.subplots(2, len(settings), figsize=(6 * len(settings), 6), squeeze=False, sharex=True)
    ends = [r.t_s[-1] for r in results if r.success and r.t_s]
    grid = np.arange(0.0, max(ends, default=limit_s) + STEP_S, STEP_S)
    for col, setting in enumerate(settings):
        for config in configs:
            ok = [r for r in results if r.setting == setting and r.config == config and r.success]
            for row, key, scale in ((0, "position_error_m", 100.0), (1, "yaw_error_deg", 1.0)):
                if not ok or (row == 1 and setting != "yaw_on"):
                    continue
                # Each flight holds its last value after it ended, so all curves cover the same span.
                curves = np.stack([np.interp(grid, r.t_s, np.asarray(getattr(r, key)) * scale) for r in ok])
                mean, std = curves.mean(axis=0), curves.std(axis=0)
                ax = axes[row, col]
                ax.plot(grid, mean, label=f"{CONFIG_NAMES.get(config, config)} ({len(ok)} flights)")
                ax.fill_between(grid, mean - std, mean + std, alpha=0.25)
        axes[0, col].set_title(SETTING_TITLES.get(setting, setting))
        axes[0, col].set_ylabel("position error [cm]")
        axes[0, col].axhline(30.0, color="grey", linestyle=":", label="success radius")
        axes[1, col].set_ylabel("orientation error [deg]" if setting == "yaw_on" else "(yaw disabled)")
        axes[1, col].set_xlabel("time since start [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def probe_commands(controller: str, config: str, goal: np.ndarray, xs: np.ndarray, ys: np.ndarray, z: float,
                   yaw: float = 0.0, steps: int = 12) -> np.ndarray:  # fmt: skip
    """(len(ys), len(xs), 2) mean roll and pitch commands of the controller, hovering still at each point.

    Each point is a fresh controller fed `steps` steps of a drone standing still in the air there, facing
    `yaw`: the mocap pose, zero velocity, level attitude, 1 g up, a full battery and, for the LiDAR
    configurations, each sensor's noise-free range along its boresight to the cage.
    """
    out = np.zeros((len(ys), len(xs), 2))
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    layout = read_layout(layout_path("flyhil_quad_tof.toml"))
    mounts = np.array([m.position_m for m in layout.sensors])
    boresights = np.array([m.direction for m in layout.sensors])
    rot = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    scene = Scene(CageConfig(), TofModelConfig())
    lidar = "lidar" in config_streams(config)
    for iy, y in enumerate(ys):
        for ix, x in enumerate(xs):
            streams = StepAssembly(LoopConfig(config=config), boresights if lidar else None)
            if lidar:
                ranges = [scene.cast(np.array([x, y, z]) + rot @ m, (rot @ d)[None, :])[0][0]
                          for m, d in zip(mounts, boresights, strict=True)]  # fmt: skip
            # The policy's own map: a goal trim would integrate over the settling steps.
            ctrl = make_controller(controller, ControlLimits(), seed=0, trim=TrimConfig(source="off"))
            ctrl.reset(goal)
            committed = np.zeros((2, SUB_ACTIONS, 4))
            for k in range(steps):
                for j in range(SUB_ACTIONS):
                    t = k * STEP_S + (j + 1) * SUB_STEP_S
                    streams.mocap(t, MocapSample(t, (x, y, z), q))
                    streams.push("imu_attitude", t, [0.0, 0.0, math.degrees(-yaw) % 360])
                    streams.push("imu_acc", t, [0.0, 0.0, 1.0])
                streams.push("battery", k * STEP_S, [16.0])
                if lidar:
                    streams.push("lidar", (k + 1) * STEP_S, ranges)
                streams.marker(k * STEP_S, MocapSample(k * STEP_S, tuple(goal[:3]), tuple(goal[3:7])))
                _, obs = streams.observe((k + 1) * STEP_S)
                act = ctrl.act(obs, committed, goal, streams.measured())
                committed = np.stack([committed[1], act])
            out[iy, ix] = act[:, :2].mean(axis=0)
    return out


def quiver(controller: str, config: str, goal: np.ndarray, path: Path) -> None:
    """The paper's quiver figure for one goal."""
    xs = ys = np.linspace(-1.3, 1.3, 11)
    cmd = probe_commands(controller, config, goal, xs, ys, float(goal[2]))
    roll, pitch = cmd[..., 0], cmd[..., 1]
    # Facing +x (yaw 0): pitch forward (nose down) pushes +x, roll right pushes -y.
    u, v = pitch, -roll
    mag = np.hypot(u, v)
    fig, ax = plt.subplots(figsize=(6, 5.5))
    gx, gy = np.meshgrid(xs, ys)
    q = ax.quiver(gx, gy, u, v, mag, cmap="viridis", pivot="mid")
    fig.colorbar(q, ax=ax, label="|command| (normalised)")
    ax.plot(goal[0], goal[1], "o", color="red", markersize=10, label="goal")
    (x0, x1), (y0, y1), _ = CageConfig().bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(f"{CONFIG_NAMES.get(config, config)}: roll/pitch commands at {goal[2]:.1f} m, facing +x")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(out: Path, results: list[FlightResult], scenario: Scenario, settings: list[str], configs: list[str],
                 controller: str, command: str, wall_s: float, trim: str = "auto") -> Path:  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    write_csv(results, out / "results.csv")
    error_over_time(results, settings, configs, out / "error_over_time.png", scenario.rules.time_limit_s)
    goal = np.array([0.5, 0.5, 1.0, 1.0, 0.0, 0.0, 0.0])
    drawn = [(c, out / f"quiver_{c}.png") for c in configs]
    for c, p in drawn:
        quiver(controller, c, goal, p)
    r = scenario.rules
    failures = [x for x in results if x.error]
    lines = [
        f"# Fly to marker: {controller}",
        "",
        f"Scenario file `{scenario.path}` ({scenario.name}): {sum(len(scenario.settings[s].pairs) for s in settings)} "
        f"start/goal pairs, {len(results)} flights in all. Success: within {r.success_radius_m * 100:.0f} cm "
        f"(and {r.success_yaw_deg:.0f} deg with yaw active) of the goal for {r.success_hold_s:.0f} s in a row; "
        f"final error over the {r.final_error_s:.0f} s after; time limit {r.time_limit_s:.0f} s. Judged on the sim's "
        "ground truth every 72 ms.",
        "",
        f"Command: `{command}` ({wall_s:.0f} s wall time)."
        + (
            " The PID is a baseline, not the paper's method: it flies on the mocap measurement whatever the drone "
            "configuration, and the paper reports no PID, so its column shows the paper's learnt controller."
            if is_baseline(controller)
            else f" Goal trim: `{trim}` (`--trim off`: the policy alone)."
        ),
        "",
        table(results, settings, configs, controller),
        "![error over time](error_over_time.png)",
        "",
        "*Position (and orientation) error over time of the successful flights: mean, with one std shaded.*",
        "",
    ]
    for c, p in drawn:
        lines += [f"![quiver {c}]({p.name})", "",
                  f"*{CONFIG_NAMES.get(c, c)}: the controller's roll and pitch commands over the cage for a goal at "
                  f"({goal[0]:.1f}, {goal[1]:.1f}, {goal[2]:.1f}) m, hovering still and facing +x.*", ""]  # fmt: skip
    lines += ["## Flights", "", "Every flight is a row of `results.csv`; replay one with `rerun <file>.rrd`.", ""]
    lines += ["| setting | config | pair | repeat | success | time [s] | final error [cm] | recording |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for x in results:
        rec = Path(x.recording).name if x.recording else ""
        lines.append(f"| {x.setting} | {x.config} | {x.pair} | {x.repeat} | {'yes' if x.success else 'no'} | "
                     f"{x.time_to_success_s:.2f} | {x.final_position_error_cm:.1f} | "
                     f"{f'[{rec}](recordings/{rec})' if rec else ''} |")  # fmt: skip
    if failures:
        lines += ["", "## Flights that failed with an error", ""]
        lines += [f"- {x.setting} / {x.config} / pair {x.pair} / repeat {x.repeat}: {x.error}" for x in failures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
