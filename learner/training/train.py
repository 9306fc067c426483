"""Training: the latent dynamics model and the model-based actor-critic, interleaved (Algorithm "Model-based
Actor-Critic", the optimisation part). Read top to bottom: the config, its presets (learner/configs/
presets.toml), then `train`.

Two phases. First `iterations` model iterations: one model update on a batch of windows (ELBO + reward),
then, after `agent_start` model-only iterations, one imagined batch from random filtered states of that batch,
an actor update and a critic update with a Polyak-averaged target (the paper's interleaved loop). Then
`agent_iterations` controller iterations on the frozen model: every training window is filtered once, and
each iteration imagines from random states of that pool with goals drawn anew from the goal box. There a
controller update needs no model update beside it, which would about double its cost
(benchmarks/bench_learner.py measures both), so the controller gets all its updates this way in the drone
presets. Each part has its own Adam optimiser and update rate.

Outputs in the run folder: checkpoint.pt (everything, to resume), controller.pt (the onboard parts only),
train_log.jsonl (the config and code version, then one line of metrics per evaluation, and the code version
wherever a run was resumed) and model_predictions.png beside it. A run may begin from another run's model
phase where nothing in it differs (`model_phase_key`, `adopt_model_phase`). Checkpoints are written
atomically; a non-finite loss term or gradient stops the run naming the term, before any parameter is
touched, and the last good checkpoint stays as it was.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from learner.config import from_dict
from learner.model.agent import AgentConfig, Policy, Value
from learner.model.checkpoint import atomic_torch_save, save_controller
from learner.model.inputs import ACT_DIM, CHANNELS, GOAL_DIM, DataConfig, goal_features, goal_yaw
from learner.model.reward import reward
from learner.model.vld import VLD, VLDConfig, relative_goal_dim
from learner.onboard.episode import load_folder
from learner.onboard.recorder import code_version
from learner.paths import atomic_write
from learner.timing import SUB_ACTIONS
from learner.training.figures import column_index, figure_stream, plot_predictions
from learner.training.imagination import actor_gradients, agent_losses, polyak
from learner.training.losses import LossWeights, gaussian_nll, model_loss, prediction_errors, readout_loss
from learner.training.presets import composed, merge
from learner.training.windows import Windows, estimate_action_delay, split_episodes


@dataclass
class TrainConfig:
    seed: int = 0
    device: str = "cpu"  # "cuda" only when asked for; an error if there is none
    threads: int = 1  # CPU threads for torch: these small networks run faster on one (per-op overhead dominates)
    iterations: int = 100_000  # model iterations (with the agent interleaved from agent_start on)
    agent_iterations: int = 0  # then controller-only iterations on the frozen model
    reward_iterations: int = 0  # before those: the reward head alone, on the filtered pool (see fit_reward)
    reward_batch: int = 512
    model_batch: int = 64
    model_lr: float = 3e-4
    grad_clip: float = 1.0  # gradient-norm clip for the model, the actor and the critic
    kl_warmup: int = 1000  # iterations over which the KL weight rises linearly from 0 to 1
    agent_start: int = 2000  # model-only iterations before the actor and critic train
    # A warm start (`train(warm_start=...)`) also takes the other run's policy and critic. False: only its
    # model, with a fresh policy and critic trained from the start (presets.toml's [presets.harness]).
    warm_agent: bool = True
    model_every: int = 1  # update rates, in iterations
    actor_every: int = 1
    critic_every: int = 1
    eval_every: int = 500  # held-out metrics, the log line and the figure
    checkpoint_every: int = 1000
    figure_columns: tuple[str, ...] = ("mocap_pose[0]", "mocap_pose[2]", "mocap_velocity[0]", "mocap_velocity[2]")
    data: DataConfig = field(default_factory=DataConfig)
    vld: VLDConfig = field(default_factory=VLDConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    loss: LossWeights = field(default_factory=LossWeights)


# What a run may change on resuming: more iterations of either phase, another device. Any other change makes
# another run.
RESUMABLE = ("iterations", "agent_iterations", "device", "threads")


def same_run(cfg: TrainConfig) -> dict[str, Any]:
    """The config as a checkpoint must match it to be resumed."""
    return {k: v for k, v in dataclasses.asdict(cfg).items() if k not in RESUMABLE}


def agent_parts(cfg: TrainConfig) -> tuple[Policy, Value]:
    """A fresh policy and critic, drawn from torch's random stream (after the model's draws, in `train`)."""
    state_dim, goal_dim = cfg.vld.z_dim + cfg.vld.s_dim, GOAL_DIM + relative_goal_dim(cfg.vld)
    return Policy(state_dim, goal_dim, cfg.agent), Value(state_dim, goal_dim, cfg.agent)


def agent_optimisers(cfg: TrainConfig, policy: Policy, value: Value) -> tuple[torch.optim.Adam, torch.optim.Adam]:
    """The actor's and the critic's Adams (apart from the model's, so the actor's loss never moves the model)."""
    actor = torch.optim.Adam(policy.parameters(), cfg.agent.policy_lr)
    return actor, torch.optim.Adam(value.parameters(), cfg.agent.value_lr)


def model_phase_key(cfg: TrainConfig) -> str | None:
    """What every number of the model phase depends on, so that runs with the same key train the same model
    phase, to the bit: the config less the agent's part and the controller iterations, and how many random
    draws the policy and critic take at their start (before the model phase's own draws). None where the agent
    trains inside the model phase (`agent_start` before its end), and off the CPU, where training is not
    reproducible to the bit."""
    if cfg.agent_start < cfg.iterations or cfg.device != "cpu":
        return None
    with torch.random.fork_rng():
        torch.manual_seed(0)
        agent_parts(cfg)
        draws = hashlib.sha256(torch.get_rng_state().numpy().tobytes()).hexdigest()
    config = {k: v for k, v in same_run(cfg).items() if k != "agent"} | {"iterations": cfg.iterations}
    return json.dumps({"config": config, "agent_draws": draws}, sort_keys=True)


def agent_start_digest(cfg: TrainConfig) -> str:
    """A digest of the policy's and critic's starting values from a fixed random state: a run adopting another's
    model phase takes that run's agent as it began, which is its own only where these match."""
    with torch.random.fork_rng():
        torch.manual_seed(0)
        values = [p.detach().numpy().tobytes() for part in agent_parts(cfg) for p in part.parameters()]
    return hashlib.sha256(b"".join(values)).hexdigest()


def write_log(path: Path, lines: list[dict]) -> None:
    """A training log in whole, one JSON line per record, by a rename (a kill leaves the old one)."""
    atomic_write(path, lambda fh: fh.write("".join(json.dumps(x) + "\n" for x in lines).encode()))


def adopt_model_phase(cfg: TrainConfig, shared: str | Path, out_dir: str | Path) -> None:
    """Begin run `cfg` in out_dir where another run's model phase ended (shared/checkpoint.pt at the end of its
    model phase, with the same `model_phase_key`): its model, model optimiser and random streams, with the
    policy and critic as they began there, which the model phase left untouched, under this config's own
    settings. `train(cfg, ..., out_dir)` then goes on as the run alone would, to the bit. The log begins with
    the shared phase's, its first line naming it (`model_phase_from`). A run already begun is left alone."""
    shared, out_dir = Path(shared), Path(out_dir)
    if (out_dir / "checkpoint.pt").exists():
        return
    ckpt = torch.load(shared / "checkpoint.pt", map_location="cpu", weights_only=True)
    if model_phase_key(cfg) is None or ckpt.get("model_phase_key") != model_phase_key(cfg):
        raise ValueError(f"{shared} trained another model phase than this config's: it cannot be adopted")
    if ckpt.get("agent_start", digest := agent_start_digest(cfg)) != digest:  # older checkpoints lack it
        raise ValueError(f"{shared}: its policy and critic began otherwise than this config's: it cannot be adopted")
    if ckpt["iteration"] != cfg.iterations or ckpt["opt_policy"]["state"] or ckpt["opt_value"]["state"]:
        raise ValueError(f"{shared} is at iteration {ckpt['iteration']}, not the end of its model phase, "
                         f"{cfg.iterations}: train it there first")  # fmt: skip
    policy, value = agent_parts(cfg)
    for part, name in ((policy, "policy"), (value, "value")):  # the shared start's draws; this config's buffers
        part.load_state_dict({k: ckpt[name][k] for k, _ in part.named_parameters()}, strict=False)
    opt_policy, opt_value = agent_optimisers(cfg, policy, value)
    lines = [json.loads(line) for line in (shared / "train_log.jsonl").read_text().splitlines() if line.strip()]
    first = lines[0] | {"config": dataclasses.asdict(cfg), "model_phase_from": os.path.relpath(shared, out_dir)}
    log = [first, *(x for x in lines[1:] if x["iteration"] <= cfg.iterations)]
    out_dir.mkdir(parents=True, exist_ok=True)
    write_log(out_dir / "train_log.jsonl", log)
    agent = {"policy": policy, "value": value, "target": copy.deepcopy(value), "opt_policy": opt_policy,
             "opt_value": opt_value}  # fmt: skip
    kept = ("iteration", "model_iterations", "model_phase_key", "agent_start", "torch_rng", "numpy_rng", "model",
            "opt_model")  # fmt: skip
    body = {k: ckpt[k] for k in kept} | {"config": json.dumps(same_run(cfg), sort_keys=True)}
    atomic_torch_save(body | {k: v.state_dict() for k, v in agent.items()}, out_dir / "checkpoint.pt")


def resolve(config: str = "mocapvel", preset: str = "default", overrides: dict[str, Any] | None = None) -> dict:
    """The training config as a plain tree: the typed defaults, the drone configuration's overlay, each of the
    comma-separated `preset` names (or TOML files) left to right, then `overrides`."""
    over = {k: v for k, v in composed(config, preset).items() if k != "pipeline"}
    raw = merge(dataclasses.asdict(TrainConfig()), over)
    return json.loads(json.dumps(merge(raw, overrides or {})))  # tuples as lists, as a TOML file has them


def load_config(config: str = "mocapvel", preset: str = "default", overrides: dict[str, Any] | None = None
                ) -> TrainConfig:  # fmt: skip
    """The typed training config of `resolve`; an unknown key anywhere, or a figure column of a stream the model
    does not see, is an error that names it."""
    where = f"--config {config} --preset {preset}"
    cfg = from_dict(TrainConfig, resolve(config, preset, overrides), where)
    for spec in cfg.figure_columns:
        try:
            figure_stream(spec, cfg.data.streams)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    return cfg


class TrainingDiverged(RuntimeError):
    """A loss term or gradient became NaN or infinite; the message names it."""


def check_finite(terms: dict[str, torch.Tensor], iteration: int, last_good: str) -> None:
    for name, value in terms.items():
        value = float(value.detach())
        if not math.isfinite(value):
            raise TrainingDiverged(
                f"iteration {iteration}: loss term {name!r} is {value}; stopped before updating, "
                f"last good checkpoint kept: {last_good}"
            )


def clipped_step(opt: torch.optim.Optimizer, params: list[torch.Tensor], clip: float, name: str, it: int, good: str):
    norm = torch.nn.utils.clip_grad_norm_(params, clip)
    check_finite({f"gradient of {name}": norm}, it, good)
    opt.step()


def train(
    cfg: TrainConfig,
    data_dir: str | Path,
    out_dir: str | Path,
    progress: bool = True,
    warm_start: str | Path | None = None,
) -> dict[str, float]:
    """Train from the episodes in data_dir into out_dir (resuming what is there). A new run may start from the
    networks and optimisers of another run's checkpoint.pt (`warm_start`), as the paper's algorithm goes on
    optimising the same model and controller after each collection. Returns the last metrics."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.device != "cpu" and not torch.cuda.is_available():
        raise ValueError(f"device {cfg.device!r} asked for, but torch sees no CUDA device")
    device = torch.device(cfg.device)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    # Data: whole episodes held out; the alignment of controls checked against the configured delay.
    episodes = load_folder(data_dir, cfg.data.streams)
    train_eps, val_eps = split_episodes(episodes, cfg.data.val_fraction, cfg.seed)
    residuals = estimate_action_delay(train_eps, cfg.data.streams)
    best_delay = min(residuals, key=residuals.get)
    alignment = {"configured_delay": cfg.data.action_delay, "best_delay": best_delay, "residuals": residuals}
    if best_delay != cfg.data.action_delay:
        tqdm.write(
            f"warning: the data fits action_delay {best_delay} best, the config says {cfg.data.action_delay} "
            f"(relative residual by delay: {residuals}): check the recorder's alignment"
        )
    yaw_settings = {e.yaw_enabled for e in episodes}
    if len(yaw_settings) > 1:
        raise ValueError(f"{data_dir} mixes flights with and without yaw actuation; a run trains on one setting")
    yaw_enabled = yaw_settings.pop()
    windows, val = Windows(train_eps, cfg.data), Windows(val_eps, cfg.data).all_windows()
    val = {k: torch.from_numpy(v).to(device) for k, v in val.items()}
    obs_slices, obs_dim = episodes[0].obs_slices, windows.x[0].shape[1]
    figure_columns = {c: column_index(c, cfg.data.streams, obs_slices, cfg.data.imu_yaw) for c in cfg.figure_columns}

    # Model, agent, optimisers: three Adams, so the actor's loss can never move the model or the critic.
    model = VLD(cfg.vld, obs_dim, ACT_DIM, GOAL_DIM).to(device)
    model.reward_terms = (cfg.data.goal_scale, cfg.data.reward_scale, yaw_enabled)
    policy, value = (part.to(device) for part in agent_parts(cfg))
    target = copy.deepcopy(value).requires_grad_(False)
    opt_model = torch.optim.Adam(model.parameters(), cfg.model_lr)
    opt_policy, opt_value = agent_optimisers(cfg, policy, value)
    parts = {"model": model, "policy": policy, "value": value, "target": target}
    optimisers = {"opt_model": opt_model, "opt_policy": opt_policy, "opt_value": opt_value}

    # Resume (see RESUMABLE).
    ckpt_path, config_text = out_dir / "checkpoint.pt", json.dumps(same_run(cfg), sort_keys=True)
    phase_key, agent_start = model_phase_key(cfg), agent_start_digest(cfg)
    start, last_good = 0, "none yet"
    if ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)  # load_state_dict moves it
        if ckpt["config"] != config_text:
            raise ValueError(f"{out_dir} holds a run with another config; choose a new --out")
        if ckpt["iteration"] > ckpt.get("model_iterations", cfg.iterations) != cfg.iterations:
            raise ValueError(
                f"{out_dir}: its controller phase began after {ckpt['model_iterations']} model iterations; "
                f"iterations = {cfg.iterations} would train the model under a trained controller; choose a new --out"
            )
        for name, obj in (parts | optimisers).items():
            obj.load_state_dict(ckpt[name])
        torch.set_rng_state(ckpt["torch_rng"])
        if "cuda_rng" in ckpt and device.type == "cuda":
            torch.cuda.set_rng_state(ckpt["cuda_rng"], device)
        rng.bit_generator.state = ckpt["numpy_rng"]
        start, last_good = ckpt["iteration"], f"{ckpt_path} (iteration {ckpt['iteration']})"
    elif warm_start is not None:
        ckpt = torch.load(Path(warm_start), map_location="cpu", weights_only=True)
        for name, obj in (parts | optimisers).items():
            if cfg.warm_agent or name in ("model", "opt_model"):
                obj.load_state_dict(ckpt[name])

    if not yaw_enabled:
        # The drone holds yaw at centre when yaw actuation is disabled (CommandShaper), so the imagined flights
        # must too: else the policy exploits what the model made of yaw commands it only saw flown as nothing.
        policy.scale[CHANNELS.index("yaw")] = 0.0

    def save(iteration: int) -> str:
        atomic_torch_save(
            {"config": config_text, "iteration": iteration, "model_iterations": cfg.iterations,
             "model_phase_key": phase_key, "agent_start": agent_start, "torch_rng": torch.get_rng_state(),
             "numpy_rng": rng.bit_generator.state}
            | ({"cuda_rng": torch.cuda.get_rng_state(device)} if device.type == "cuda" else {})
            | {k: v.state_dict() for k, v in (parts | optimisers).items()},
            ckpt_path,
        )  # fmt: skip
        readout = model.reward if cfg.vld.relative_goal else None
        save_controller(out_dir / "controller.pt", model.filter, policy, cfg.data, obs_slices, iteration, readout)
        return f"{ckpt_path} (iteration {iteration})"

    def agent_update(start_states: dict[str, torch.Tensor], it: int) -> dict[str, torch.Tensor]:
        actor_loss, critic_loss, m = agent_losses(
            model, policy, value, target, start_states, cfg.agent, cfg.data.action_delay
        )
        check_finite(m | {"actor loss": actor_loss, "value loss": critic_loss}, it, last_good)
        if it % cfg.actor_every == 0:
            actor_gradients(actor_loss, policy)  # the model and critic get no gradient from the actor
            clipped_step(opt_policy, list(policy.parameters()), cfg.grad_clip, "the actor loss", it, last_good)
        if it % cfg.critic_every == 0:
            opt_value.zero_grad(set_to_none=True)
            critic_loss.backward()
            clipped_step(opt_value, list(value.parameters()), cfg.grad_clip, "the value loss", it, last_good)
            polyak(target, value, cfg.agent.target_rate)
        return m | {"value_loss": critic_loss.detach()}

    log_path = out_dir / "train_log.jsonl"
    total = cfg.iterations + cfg.agent_iterations
    if start == 0:
        first = {
            "iteration": 0,
            "alignment": alignment,
            "config": dataclasses.asdict(cfg),
            "code_version": code_version(),
        }
        log_path.write_text(json.dumps(first) + "\n")
        metrics: dict[str, float] = {}
    else:
        # Lines past the checkpoint (a kill between a line and its checkpoint) are trained again: dropped here. The
        # last figures go on into the next lines, as in a run never stopped.
        kept_lines = [x for x in map(json.loads, log_path.read_text().splitlines()) if x["iteration"] <= start]
        if start < total:  # what code trains on from here, which may not be the code that began the run
            kept_lines.append({"iteration": start, "resumed_at": code_version()})
        write_log(log_path, kept_lines)
        figures = [x for x in kept_lines[1:] if "resumed_at" not in x]
        metrics = {k: v for k, v in figures[-1].items() if k != "iteration"} if figures else {}
    bar = tqdm(range(start, total), desc="train", unit="it", disable=not progress, initial=start, total=total)
    pool: dict[str, torch.Tensor] | None = None
    for it in bar:
        step_metrics: dict[str, torch.Tensor] = {}
        agent_turn = it % cfg.actor_every == 0 or it % cfg.critic_every == 0
        if it < cfg.iterations:
            batch = {k: torch.from_numpy(v).to(device) for k, v in windows.sample(cfg.model_batch, rng).items()}
            if it % cfg.model_every == 0:
                loss, m = model_loss(model, batch, cfg.loss, kl_scale=min(1.0, (it + 1) / cfg.kl_warmup))
                check_finite(m | {"model loss": loss}, it, last_good)
                opt_model.zero_grad(set_to_none=True)
                loss.backward()
                clipped_step(opt_model, list(model.parameters()), cfg.grad_clip, "the model loss", it, last_good)
                step_metrics |= m
            if it >= cfg.agent_start and agent_turn:
                step_metrics |= agent_update(imagination_starts(model, batch, cfg.agent.batch, rng), it)
        else:
            if pool is None:
                bar.set_description("train controller")
                pool = filtered_pool(model, windows.all_windows(), device)
                if it == cfg.iterations:  # once; a run resumed later has the fitted head in its checkpoint
                    metrics |= fit_reward(model, pool, cfg, rng, yaw_enabled)
                model.requires_grad_(False)
            if agent_turn:
                step_metrics |= agent_update(
                    pool_starts(pool, cfg.agent.batch, rng, cfg.data, cfg.agent.near_goal_fraction), it
                )

        if (it + 1) % cfg.eval_every == 0 or it + 1 in (cfg.iterations, total):
            # The model's last figures stay in the log lines of the controller phase, beside the agent's.
            metrics |= {k: float(v) for k, v in step_metrics.items()} | prediction_errors(model, val["x"], val["u"])
            with log_path.open("a") as fh:
                fh.write(json.dumps({"iteration": it + 1, **metrics}) + "\n")
            plot_predictions(model, val["x"][0], val["u"][0], figure_columns, out_dir / "model_predictions.png")
            shown = ("elbo", "kl_z", "reward", "pred_1step_mse", "pred_10step_mse", "imagined_return")
            bar.set_postfix({k: f"{metrics[k]:.3g}" for k in shown if k in metrics})
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 in (cfg.iterations, total):
            last_good = save(it + 1)
    bar.close()
    return metrics


@torch.no_grad()
def filtered_pool(model: VLD, windows: dict[str, np.ndarray], device: torch.device, chunk: int = 64):
    """Every step of the given windows, filtered (posterior means, so a resumed run rebuilds the same pool),
    with its committed actions and the goal's yaw features (the controller phase's imagination starts), and
    the action flown, the mocap truth and the goal's orientation (what fit_reward recomputes rewards from)."""
    parts: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("z", "s", "committed", "goal_yaw", "a", "truth", "goal_quat")
    }
    for i in range(0, len(windows["x"]), chunk):
        w = {k: torch.from_numpy(v[i : i + chunk]).to(device) for k, v in windows.items()}
        out = model.filter.run(w["x"], w["u"], mean_only=True)
        parts["z"].append(out["z"].flatten(0, 1))
        parts["s"].append(out["s"].flatten(0, 1))
        committed = torch.stack([w["prev"], w["a"]], 2).flatten(0, 1)
        parts["committed"].append(committed.view(-1, 2, SUB_ACTIONS, len(CHANNELS)))
        parts["goal_yaw"].append(w["goal"][..., 3:].flatten(0, 1))
        for key in ("a", "truth", "goal_quat"):
            parts[key].append(w[key].flatten(0, 1))
    return {k: torch.cat(v) for k, v in parts.items()}


def offsets_within(rng: np.random.Generator, n: int, radius: float, radius_power: float) -> np.ndarray:
    """n random 3D offsets no longer than `radius`: uniform directions, lengths radius * U^radius_power
    (1/3 spreads them uniformly over the ball; 1 puts more of them near the centre)."""
    offset = rng.normal(size=(n, 3))
    offset *= radius * rng.random((n, 1)) ** radius_power / np.linalg.norm(offset, axis=1, keepdims=True)
    return offset


def fit_reward(
    model: VLD, pool: dict[str, torch.Tensor], cfg: TrainConfig, rng: np.random.Generator, yaw_enabled: bool
) -> dict[str, float]:
    """Fit the reward head alone on the filtered pool, with goals relabelled and rewards recomputed from the
    mocap truth: half uniform in the goal box, half within `near_goal_m` of the drone, because the model
    phase's relabelled goals are mostly far away (docs/experiments/harness-learner.md). The filter is not
    touched; the z are posterior means. Returns the head's RMSE on near and far goals."""
    head = model.reward
    head.requires_grad_(True)
    opt = torch.optim.Adam(head.parameters(), cfg.model_lr)
    d = cfg.data

    def batch(n: int, near: bool) -> tuple[torch.Tensor, ...]:
        idx = rng.integers(0, len(pool["z"]), n)
        truth = pool["truth"][idx].cpu().numpy()
        if near:
            pos = truth[:, :3] + offsets_within(rng, n, d.near_goal_m, radius_power=1.0)
        else:
            pos = rng.uniform(d.goal_low, d.goal_high, (n, 3))
        goal = np.concatenate([pos, pool["goal_quat"][idx].cpu().numpy()], 1).astype(np.float32)
        acts = pool["a"][idx]
        r = reward(truth[:, :3], pos, truth[:, 6], goal_yaw(goal), truth[:, 3:6],
                   acts.cpu().numpy().reshape(n, SUB_ACTIONS, len(CHANNELS)), yaw_enabled)  # fmt: skip
        dev = pool["z"].device
        g = torch.from_numpy(goal_features(goal, d.goal_scale)).to(dev)
        return pool["z"][idx], acts, g, torch.from_numpy(r * d.reward_scale).to(dev)

    for i in range(cfg.reward_iterations):
        if model.cfg.reward_head == "readout":  # the truth needs no relabelled goals
            idx = torch.from_numpy(rng.integers(0, len(pool["z"]), cfg.reward_batch)).to(pool["z"].device)
            loss = readout_loss(model.reward(pool["z"][idx]), pool["truth"][idx]).mean()
        else:
            z, a, g, r = batch(cfg.reward_batch, near=bool(i % 2))
            loss = gaussian_nll(r, *model.reward_dist(z, a, g)).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(head.parameters(), cfg.grad_clip)
        opt.step()
    with torch.no_grad():
        rmse = {}
        for near in (True, False):
            z, a, g, r = batch(4 * cfg.reward_batch, near)
            rmse[f"reward_fit_rmse_{'near' if near else 'far'}"] = float(
                (model.reward_mean(z, a, g) - r).pow(2).mean().sqrt()
            )
    return rmse


def pool_starts(
    pool: dict[str, torch.Tensor], n: int, rng: np.random.Generator, data: DataConfig, near_fraction: float = 0.0
):
    """n random states of the pool, each with a goal position drawn uniformly from the goal box (its yaw kept,
    as relabelling keeps it)."""
    idx_np = rng.integers(0, len(pool["z"]), n)
    idx = torch.from_numpy(idx_np).to(pool["z"].device)
    pos = rng.uniform(data.goal_low, data.goal_high, (n, 3))
    if near_fraction:
        k = round(near_fraction * n)
        offset = offsets_within(rng, k, data.near_goal_m, radius_power=1 / 3)  # uniform in the ball
        pos[:k] = np.clip(pool["truth"][idx_np[:k], :3].cpu().numpy() + offset, data.goal_low, data.goal_high)
    pos = pos / data.goal_scale
    goal = torch.cat([torch.from_numpy(pos.astype(np.float32)).to(pool["z"].device), pool["goal_yaw"][idx]], -1)
    return {"z": pool["z"][idx], "s": pool["s"][idx], "committed": pool["committed"][idx], "goal": goal}


@torch.no_grad()
def imagination_starts(model: VLD, batch: dict[str, torch.Tensor], n: int, rng: np.random.Generator):
    """n random filtered states of the batch's windows, detached, with their committed actions and goals."""
    out = model.filter.run(batch["x"], batch["u"])
    b, t = out["z"].shape[:2]
    idx = torch.from_numpy(rng.integers(0, b * t, n)).to(out["z"].device)
    pick = lambda v: v.flatten(0, 1)[idx]  # noqa: E731
    committed = torch.stack([pick(batch["prev"]), pick(batch["a"])], 1).view(n, 2, SUB_ACTIONS, len(CHANNELS))
    return {"z": pick(out["z"]), "s": pick(out["s"]), "committed": committed, "goal": pick(batch["goal"])}
