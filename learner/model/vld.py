"""Switching-linear variational latent dynamics: the paper's section "Variational Latent Dynamics".

Generative model, per 72 ms step (u_t drives z_t -> z_{t+1}; `DataConfig.action_delay` in learner.model.inputs
says which recorded action that is):
    s_t ~ N(g(s_{t-1}, z_{t-1}, u_{t-1}))                      transition over s (Gaussian MLP)
    alpha_t = sigmoid(W s_t + b)                                mixing weights over m base matrices
    A_t = sum_i alpha_t^(i) A^(i), B_t and C_t the same way
    z_t ~ N(z_{t-1} + A_t z_{t-1} + B_t u_{t-1}, C_t)           locally linear transition over z
    x_t ~ N(decoder(z_t))                                       likelihood p(x_t | z_t), diagonal Gaussian
    r_t ~ N(reward(sg(z_t), a_t, goal))                         learnt reward, gradient into z stopped

The reward head comes in two kinds (`reward_head`). "mlp", the paper's: an MLP from (z, a, goal) to r. And
"readout": an MLP reads the mocap truth (position, velocity, yaw) out of sg(z), trained on the recorded
truth, and r is the paper's formula (learner.model.reward) of that readout, the goal and the action. The paper's
MLP must learn a squared distance to goals relabelled anywhere in the cage, and its error near the goal is as
large as the reward differences that place the drone there; the readout's reward is exact for an exact
readout (docs/experiments/harness-learner.md).
With `relative_goal` the policy and the value also see the goal minus the read-out position and the
read-out velocity, both in the drone's heading frame, where roll and pitch act (`goal_inputs`); with
`relative_yaw` also the yaw error to the goal, as its cosine and sine.

Documented departures from the bare equations (the paper allows them; the reference code does the same):
  * residual form (`residual`, the paper preset turns it off): the mean is z + A_t z + B_t u rather than
    A_t z + B_t u, so an untrained model predicts "nothing changes" instead of "everything decays to zero";
    base matrices start at randn / (m n_z) and carry an L1 penalty (weight `base_l1` in the loss table).
  * C^(i) are diagonal variance vectors kept positive by a softplus; every variance is floored at VAR_FLOOR
    and capped at VAR_CEIL so precisions never divide by zero or overflow.
  * observations are clipped to +-OBS_CLIP before the networks: they are normalised to [-1, 1], so this
    only bites on a corrupted reading, and it keeps the filter finite for any finite input.

Inference (the filter): q_meas(z_t | x_t) and q_meas(s_t | x_t) from one MLP are fused with the transition
prior by the Gaussian product (precision form). The initial state h comes from an encoder over the first
`init_window` (x, u) pairs, an MLP or, where velocity is not observed, a GRU; z_1, s_1 = t(h).

Objective: the ELBO with analytic KLs and one reparameterised sample, trained by backpropagation through
time. The KL terms are warmed up linearly from 0 to full weight (a KL warm-up, not free nats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from learner.model import scan
from learner.model.reward import CONTROL_WEIGHT, VELOCITY_WEIGHT, YAW_WEIGHT

VAR_FLOOR = scan.VAR_FLOOR
VAR_CEIL = scan.VAR_CEIL
OBS_CLIP = 10.0


@dataclass
class VLDConfig:
    z_dim: int = 32
    s_dim: int = 32
    bases: int = 32  # m, the number of base matrices A^(i), B^(i), C^(i)
    hidden: tuple[int, ...] = (128, 128)  # every MLP of the model (1 or 2 ReLU layers in the paper)
    init_encoder: str = "mlp"  # "mlp" over the first window, or "rnn" (GRU) where velocity is not observed
    init_window: int = 3  # steps the initial-state encoder reads; onboard, the controller waits for them
    h_dim: int = 32  # the initial-state latent h
    reward_head: str = "mlp"  # "mlp": r from (z, a, goal); "readout": the paper's formula on a readout of z
    relative_goal: bool = False  # policy and value also see the goal relative to the readout, heading frame
    relative_yaw: bool = False  # ... and the yaw error to the goal's yaw, as its cosine and sine
    # The z transition's mean z + A_t z + B_t u (True), or the paper's A_t z + B_t u. A checkpoint without the
    # key was trained residual.
    residual: bool = True
    reward_nonpositive: bool = True  # the "mlp" head's mean as -softplus(.), <= 0 as the paper's rewards are


# ---------------------------------------------------------------------------------------------------------
# Diagonal Gaussians: fusion, KL, likelihood. Pure functions on (mean, var) pairs.


def fuse(mean_a: Tensor, var_a: Tensor, mean_b: Tensor, var_b: Tensor) -> tuple[Tensor, Tensor]:
    """The normalised product of two diagonal Gaussian densities, in precision form (the paper's formulas,
    rearranged so that a huge variance on one side cannot overflow the numerator)."""
    prec_a, prec_b = 1.0 / var_a, 1.0 / var_b
    var = 1.0 / (prec_a + prec_b)
    mean = var * (mean_a * prec_a + mean_b * prec_b)
    return mean, var


def bounded_var(raw: Tensor) -> Tensor:
    return (F.softplus(raw) + VAR_FLOOR).clamp(max=VAR_CEIL)


def sample(mean: Tensor, var: Tensor, generator: torch.Generator | None = None) -> Tensor:
    eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
    return mean + var.sqrt() * eps


# ---------------------------------------------------------------------------------------------------------
# Networks.


def mlp(n_in: int, n_out: int, hidden: tuple[int, ...], act: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(n_in, width), act()]
        n_in = width
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


def sequential(net: nn.Sequential, x: Tensor) -> Tensor:
    """net(x) for an `mlp`: the same operations, without nn.Module's per-call machinery for each layer (most
    of a small network's time at a small batch)."""
    for layer in net:
        kind = type(layer)
        if kind is nn.Linear:
            x = F.linear(x, layer.weight, layer.bias)
        elif kind is nn.ReLU:
            x = torch.relu(x)
        elif kind is nn.Tanh:
            x = torch.tanh(x)
        else:
            x = layer(x)
    return x


class GaussianMLP(nn.Module):
    """x -> (mean, var) of a diagonal Gaussian over `n_out` dimensions; the variance starts near `init_var`."""

    def __init__(self, n_in: int, n_out: int, hidden: tuple[int, ...], init_var: float = 0.7):
        super().__init__()
        self.net = mlp(n_in, 2 * n_out, hidden)
        self.var_shift = math.log(math.expm1(init_var))  # inverse softplus: softplus(raw + shift) ~ init_var

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        mean, raw = sequential(self.net, x).chunk(2, dim=-1)
        return mean, bounded_var(raw + self.var_shift)


class Filter(nn.Module):
    """Everything the drone runs to estimate its state: q_meas, the s and z transitions and the initial-state
    encoder. The decoder and the reward head live in `VLD`, which the drone never loads."""

    def __init__(self, cfg: VLDConfig, obs_dim: int, act_dim: int):
        super().__init__()
        self.cfg, self.obs_dim, self.act_dim = cfg, obs_dim, act_dim
        nz, ns, m = cfg.z_dim, cfg.s_dim, cfg.bases
        # q_meas(z_t | x_t) and q_meas(s_t | x_t). Their variance starts as small as the transition's (C below):
        # a measurement that starts 30 times vaguer than the prior is ignored by the fusion, and the filter then
        # takes thousands of updates to learn to listen (posterior stuck on the prior, tiny KL).
        self.meas = GaussianMLP(obs_dim, nz + ns, cfg.hidden, init_var=0.02)
        self.s_trans = GaussianMLP(ns + nz + act_dim, ns, cfg.hidden)  # g(s_{t-1}, z_{t-1}, u_{t-1})
        self.alpha = nn.Linear(ns, m)  # alpha_t = sigmoid(W s_t + b)
        self.A = nn.Parameter(torch.randn(m, nz, nz) / (m * nz))
        self.B = nn.Parameter(torch.randn(m, nz, act_dim) / (m * nz))
        # Small initial transition noise, so the prior starts confident and the KL has something to say.
        c0 = torch.rand(m, nz) / (10 * m) + 1e-4
        self.C = nn.Parameter(c0 + torch.log(-torch.expm1(-c0)))  # inverse softplus
        win_in = obs_dim + act_dim
        if cfg.init_encoder == "rnn":
            self.init_rnn = nn.GRU(win_in, cfg.hidden[-1], batch_first=True)
            self.init_head = GaussianMLP(cfg.hidden[-1], cfg.h_dim, ())
        elif cfg.init_encoder == "mlp":
            self.init_head = GaussianMLP(cfg.init_window * win_in, cfg.h_dim, cfg.hidden)
        else:
            raise ValueError(f"init_encoder {cfg.init_encoder!r}: expected 'mlp' or 'rnn'")
        self.init_t = mlp(cfg.h_dim, nz + ns, cfg.hidden)  # z_1, s_1 = t(h)

    def measure(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """q_meas for z and s: (mean_z, var_z, mean_s, var_s)."""
        mean, var = self.meas(x.clamp(-OBS_CLIP, OBS_CLIP))
        nz = self.cfg.z_dim
        return mean[..., :nz], var[..., :nz], mean[..., nz:], var[..., nz:]

    def s_prior(self, z: Tensor, s: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """p(s_t | s_{t-1}, z_{t-1}, u_{t-1}) = N(g(s_{t-1}, z_{t-1}, u_{t-1}))."""
        return self.s_trans(torch.cat([s, z, u], dim=-1))

    def z_trans(self, z: Tensor, s_next: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """p(z_t | z_{t-1}, s_t, u_{t-1}): mean (z +) A_t z + B_t u, variance C_t, mixed by alpha_t(s_t)."""
        alpha = torch.sigmoid(self.alpha(s_next))
        az = torch.einsum("bm,bmi->bi", alpha, torch.einsum("mij,bj->bmi", self.A, z))
        bu = torch.einsum("bm,bmi->bi", alpha, torch.einsum("mij,bj->bmi", self.B, u))
        var = (alpha @ F.softplus(self.C) + VAR_FLOOR).clamp(max=VAR_CEIL)
        return (z + az + bu if self.cfg.residual else az + bu), var

    def initial(self, x: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """q(h | first window): (mean_h, var_h) from x, u of shape (B, init_window, .)."""
        w = torch.cat([x.clamp(-OBS_CLIP, OBS_CLIP), u], dim=-1)
        if self.cfg.init_encoder == "rnn":
            _, last = self.init_rnn(w)
            return self.init_head(last[-1])
        return self.init_head(w.flatten(1))

    def start(self, h: Tensor) -> tuple[Tensor, Tensor]:
        zs = self.init_t(h)
        return zs[..., : self.cfg.z_dim], zs[..., self.cfg.z_dim :]

    def transition(self) -> Transition:
        """The z transition's parameters arranged for batched steps; computed once per pass (see Transition)."""
        nz, m = self.cfg.z_dim, self.cfg.bases
        # A is (m, i, j) with z_t[i] = sum_m alpha_m sum_j A[m, i, j] z[j]: as (j, m * i), z @ A_flat is every
        # base's A^(m) z at once, in one matrix product; B the same for u, stacked under A for (z, u).
        ab_flat = torch.cat([self.A.permute(2, 0, 1).reshape(nz, m * nz),
                             self.B.permute(2, 0, 1).reshape(self.act_dim, m * nz)])  # fmt: skip
        return Transition(ab_flat, F.softplus(self.C), self.alpha.weight, self.alpha.bias, self.cfg.residual)

    def prior_step(
        self,
        z: Tensor,
        s: Tensor,
        u: Tensor,
        generator: torch.Generator | None = None,
        mean_only: bool = False,
        trans: Transition | None = None,
    ) -> tuple[Tensor, Tensor]:
        """One open-loop step of the generative transition: (z_t, s_t, u_t) -> (z_{t+1}, s_{t+1}). `trans`:
        `transition()`, where the caller steps many times with the same parameters (imagination)."""
        s_mean, s_var = self.s_prior(z, s, u)
        s_next = s_mean if mean_only else sample(s_mean, s_var, generator)
        trans = self.transition() if trans is None else trans
        z_mean, z_var = trans.step(z, s_next, u)
        return (z_mean if mean_only else sample(z_mean, z_var, generator)), s_next

    def filter_step(
        self, z: Tensor, s: Tensor, u: Tensor, meas: tuple[Tensor, Tensor, Tensor, Tensor], mean_only: bool = False
    ) -> dict[str, Tensor]:
        """Fuse the transition prior from (z_{t-1}, s_{t-1}, u_{t-1}) with q_meas of x_t: one step as the drone
        runs it (LearntController), with `z_trans`; `run` computes the same, batched over the window."""
        mz, vz, ms, vs = meas
        s_prior = self.s_prior(z, s, u)
        s_post = fuse(*s_prior, ms, vs)
        s_next = s_post[0] if mean_only else sample(*s_post)
        z_prior = self.z_trans(z, s_next, u)
        z_post = fuse(*z_prior, mz, vz)
        z_next = z_post[0] if mean_only else sample(*z_post)
        return {"z": z_next, "s": s_next, "z_post": z_post, "z_prior": z_prior, "s_post": s_post, "s_prior": s_prior}

    def filter_window(self, x: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """The onboard start: the state means (z, s) after a window (B, T, .), from q(h)'s mean and then
        `filter_step` by `filter_step`, the drone's arithmetic to the bit. `run(x, u, mean_only=True)` gives the
        same to float tolerance."""
        u = u.clamp(-1.0, 1.0)
        z, s = self.start(self.initial(x[:, : self.cfg.init_window], u[:, : self.cfg.init_window])[0])
        meas = self.measure(x)
        for t in range(1, x.shape[1]):
            step = self.filter_step(z, s, u[:, t - 1], tuple(m[:, t] for m in meas), mean_only=True)
            z, s = step["z"], step["s"]
        return z, s

    def run(self, x: Tensor, u: Tensor, mean_only: bool = False) -> dict[str, Tensor]:
        """Filter whole windows: x (B, T, D), u (B, T, U) with u[:, t] driving t -> t+1. Returns time-stacked
        samples z, s (B, T, .), the posterior/prior parameters for t >= 1 (B, T-1, .) and q(h). Controls are
        clipped to their normalised range [-1, 1].

        The same steps as `filter_step`, arranged for speed: everything that does not depend on the state
        (the measurements' precisions, the controls' share of the s network's first layer and of every B^(i) u)
        is computed for all steps at once, time-major, and the steps run in `learner.model.scan`, whose
        backward is written out by hand."""
        u = u.clamp(-1.0, 1.0)
        cfg = self.cfg
        nz, ns = cfg.z_dim, cfg.s_dim
        h_mean, h_var = self.initial(x[:, : cfg.init_window], u[:, : cfg.init_window])
        z, s = self.start(h_mean if mean_only else sample(h_mean, h_var))
        # Measurements of x_1.. and the controls u_0.. that drive the steps, time-major (T-1, B, .).
        mean, var = self.meas(x[:, 1:].transpose(0, 1).clamp(-OBS_CLIP, OBS_CLIP))
        prec = 1.0 / var
        weighted = mean * prec
        u_steps = u[:, :-1].transpose(0, 1)
        lin = [layer for layer in self.s_trans.net if isinstance(layer, nn.Linear)]
        first_sz = lin[0].weight[:, : ns + nz].t()
        first_u = F.linear(u_steps, lin[0].weight[:, ns + nz :], lin[0].bias)
        trans = self.transition()
        steps = (first_u, u_steps, prec[..., :nz], weighted[..., :nz], prec[..., nz:], weighted[..., nz:])
        weights = (first_sz, trans.alpha_w, trans.alpha_b, trans.ab_flat, trans.c,
                   *(p for layer in lin[1:] for p in (layer.weight, layer.bias)))  # fmt: skip
        shape = scan.Shape(cfg.bases, cfg.residual, self.s_trans.var_shift, mean_only)
        if torch.is_grad_enabled():
            stacked = scan.FilterScan.apply(shape, z, s, *steps, *weights)
        else:
            stacked = scan.forward(shape, z, s, steps, weights)
        z_all, s_all, zpm, zpv, zm, zv, spm, spv, sm, sv = (v.transpose(0, 1) for v in stacked)
        return {"z": torch.cat([z.unsqueeze(1), z_all], 1), "s": torch.cat([s.unsqueeze(1), s_all], 1),
                "h": (h_mean, h_var), "z_post": (zpm, zpv), "z_prior": (zm, zv), "s_post": (spm, spv),
                "s_prior": (sm, sv)}  # fmt: skip


class Transition:
    """The z transition p(z_t | z_{t-1}, s_t, u_{t-1}) arranged for batched steps (`Filter.transition`): the
    same mean (z +) A_t z + B_t u and variance C_t as `Filter.z_trans`, with every base's A^(i) z + B^(i) u in
    one matrix product, of (z, u) with A and B stacked (`ab_flat`), and the mixing by alpha_t in one batched
    one. learner.model.scan steps the same way over a window."""

    def __init__(self, ab_flat: Tensor, c: Tensor, alpha_w: Tensor, alpha_b: Tensor, residual: bool):
        self.ab_flat, self.c, self.alpha_w, self.alpha_b = ab_flat, c, alpha_w, alpha_b
        self.residual = residual
        self.m, self.nz = c.shape

    def step(self, z: Tensor, s_next: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """(mean, var) of z_t from z_{t-1} (B, Z), s_t (B, S) and u_{t-1} (B, U)."""
        alpha = torch.sigmoid(F.linear(s_next, self.alpha_w, self.alpha_b))
        per_base = (torch.cat([z, u], -1) @ self.ab_flat).view(-1, self.m, self.nz)
        delta = torch.bmm(alpha.unsqueeze(1), per_base).squeeze(1)
        var = (alpha @ self.c + VAR_FLOOR).clamp(max=VAR_CEIL)
        return (z + delta if self.residual else delta), var


class VLD(nn.Module):
    """The full latent dynamics model for training: the filter plus p(x | z) and p(r | z, a, goal)."""

    def __init__(self, cfg: VLDConfig, obs_dim: int, act_dim: int, goal_dim: int):
        super().__init__()
        self.cfg = cfg
        self.filter = Filter(cfg, obs_dim, act_dim)
        self.decoder = GaussianMLP(cfg.z_dim, obs_dim, cfg.hidden, init_var=0.1)  # data live in [-1, 1]
        if cfg.reward_head not in ("mlp", "readout"):
            raise ValueError(f"vld reward_head={cfg.reward_head!r}: 'mlp' or 'readout'")
        if cfg.relative_goal and cfg.reward_head != "readout":
            raise ValueError("vld relative_goal needs reward_head = 'readout': the goal is relative to its readout")
        if cfg.relative_yaw and not cfg.relative_goal:
            raise ValueError("vld relative_yaw needs relative_goal: it adds the yaw to the relative goal")
        if cfg.reward_head == "readout":
            self.reward = mlp(cfg.z_dim, TRUTH_FEATURES, cfg.hidden)
        else:
            self.reward = GaussianMLP(cfg.z_dim + act_dim + goal_dim, 1, cfg.hidden)
        # What the readout's reward needs of the data config and the flights: goal_scale (m), reward_scale,
        # yaw_enabled. train() sets them from the data.
        self.reward_terms = (2.0, 1.0, False)

    def reward_dist(self, z: Tensor, a: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """The "mlp" head's mean and variance of p(r | z, a, goal), (..., ). The paper's reward is a sum of
        negative squares; with `reward_nonpositive` the mean is -softplus(.) <= 0, since an unconstrained head
        can extrapolate to positive rewards in imagined states no flight visited, and the policy would chase
        them into the walls."""
        if self.cfg.reward_head != "mlp":
            raise ValueError(f"reward_head {self.cfg.reward_head!r} has no reward variance; use reward_mean")
        mean, var = self.reward(torch.cat([z, a, goal], dim=-1))
        mean = mean.squeeze(-1)
        return (-torch.nn.functional.softplus(mean) if self.cfg.reward_nonpositive else mean), var.squeeze(-1)

    def readout(self, z: Tensor) -> Tensor | None:
        """The readout head's truth features of z (None for the "mlp" head). An imagined step needs them for
        both its reward and its goal inputs: computed once and passed to both, the controller phase runs
        faster (the readout is 6 of each step's 13 small layers)."""
        return self.reward(z) if self.cfg.reward_head == "readout" else None

    def reward_mean(self, z: Tensor, a: Tensor, goal: Tensor, feat: Tensor | None = None) -> Tensor:
        """The reward either head predicts; the readout's is the formula's, <= 0 by construction. `feat`:
        `readout(z)`, where the caller has it."""
        if self.cfg.reward_head == "readout":
            return readout_reward(self.reward(z) if feat is None else feat, a, goal, *self.reward_terms)
        return self.reward_dist(z, a, goal)[0]

    def goal_inputs(self, z: Tensor, goal: Tensor, feat: Tensor | None = None) -> Tensor:
        """What the policy and the value see of the goal in state z. `feat`: `readout(z)`, where the caller
        has it."""
        if not self.cfg.relative_goal:
            return goal
        feat = self.reward(z) if feat is None else feat
        return torch.cat([goal, relative_goal(feat, goal, self.reward_terms[0], self.cfg.relative_yaw)], -1)


TRUTH_FEATURES = 8  # position (3), velocity (3), cos and sin of yaw


def truth_features(truth: Tensor) -> Tensor:
    """(..., 7) mocap truth (position, velocity, yaw) -> (..., 8) what the readout head predicts: yaw as its
    cosine and sine, which have no wrap-around."""
    truth = truth.float()
    return torch.cat([truth[..., :6], torch.cos(truth[..., 6:]), torch.sin(truth[..., 6:])], -1)


def relative_goal_dim(cfg: VLDConfig) -> int:
    """How many goal features `relative_goal` adds for this config (0 without it)."""
    return (6 + 2 * cfg.relative_yaw) if cfg.relative_goal else 0


def relative_goal(feat: Tensor, goal: Tensor, goal_scale: float, yaw: bool = False) -> Tensor:
    """(..., 6): the goal minus the read-out position, and the read-out velocity, both turned into the
    drone's heading frame (the frame its roll and pitch act in), from readout features and goal features.
    With `yaw`, (..., 8): also the cosine and sine of the goal's yaw minus the read-out yaw."""
    c, s = feat[..., 6], feat[..., 7]
    norm = torch.sqrt(c * c + s * s).clamp(min=1e-6)
    c, s = c / norm, s / norm
    d = goal[..., :3] * goal_scale - feat[..., :3]
    v = feat[..., 3:6]
    parts = [c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2],
             c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]]  # fmt: skip
    if yaw:
        gc, gs = goal[..., 3], goal[..., 4]
        parts += [gc * c + gs * s, gs * c - gc * s]
    return torch.stack(parts, -1)


def readout_reward(feat: Tensor, a: Tensor, goal: Tensor, goal_scale: float, reward_scale: float,
                   yaw_enabled: bool) -> Tensor:  # fmt: skip
    """The paper's reward (learner.model.reward) of truth features (..., 8), actions (..., 32) and goal features."""
    r = -(feat[..., :3] - goal[..., :3] * goal_scale).pow(2).sum(-1)
    r = r - VELOCITY_WEIGHT * feat[..., 3:6].pow(2).sum(-1)
    r = r - CONTROL_WEIGHT * a.unflatten(-1, (8, 4)).pow(2).sum(-1).mean(-1)
    if yaw_enabled:
        c, s, gc, gs = feat[..., 6], feat[..., 7], goal[..., 3], goal[..., 4]
        r = r - YAW_WEIGHT * torch.atan2(s * gc - c * gs, c * gc + s * gs).pow(2)
    return r * reward_scale
