"""The model's losses: the negative ELBO of the variational latent dynamics, the reward fit, and the
prediction errors (the paper's section "Variational Latent Dynamics", objective)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from learner.model.vld import VLD, truth_features


@dataclass
class LossWeights:
    """Every weight of the model's loss, in one table ([loss] in a TOML config)."""

    reconstruction: float = 1.0
    kl_z: float = 1.0
    kl_s: float = 1.0
    kl_h: float = 1.0
    reward: float = 1.0
    base_l1: float = 1e-3  # L1 on the base matrices A^(i), B^(i) (the reference code's value)
    free_nats: float = 0.0  # per step, for kl_z and kl_s each: a batch-mean KL below this is not penalised
    nll_beta: float = 0.5  # beta-NLL weighting of the reconstruction (0: the plain Gaussian NLL); see beta_weights


def kl_normal(mean_q: Tensor, var_q: Tensor, mean_p: Tensor, var_p: Tensor) -> Tensor:
    """KL(N(mean_q, var_q) || N(mean_p, var_p)) per dimension."""
    return 0.5 * (torch.log(var_p / var_q) + (var_q + (mean_q - mean_p) ** 2) / var_p - 1.0)


def gaussian_nll(x: Tensor, mean: Tensor, var: Tensor) -> Tensor:
    """-log N(x; mean, var) per dimension."""
    return 0.5 * (math.log(2 * math.pi) + torch.log(var) + (x - mean) ** 2 / var)


def beta_weights(var: Tensor, beta: float) -> Tensor:
    """Per-dimension weights for the Gaussian NLL: stop-gradient(var)^beta, rescaled to a mean of 1
    (beta-NLL, Seitzer et al. 2022). With the plain NLL (beta 0) a dimension the decoder fits badly gets a
    large variance, and with it a small weight 1/var in the gradient, so it stays badly fit; position, the
    one the policy steers by, is such a dimension (docs/experiments/stabilisers.md)."""
    w = var.detach() ** beta
    return w / w.mean()


def readout_loss(feat: Tensor, truth: Tensor) -> Tensor:
    """Squared error of the readout's features (`VLD.readout`) against the truth's, summed over them: (...,).
    A plain squared error: a Gaussian NLL lets the head shrink its variance on the training flights, and it
    then reads held-out flights worse."""
    return (feat - truth_features(truth)).pow(2).sum(-1)


def model_loss(
    model: VLD, batch: dict[str, Tensor], weights: LossWeights, kl_scale: float
) -> tuple[Tensor, dict[str, Tensor]]:
    """The negative ELBO per step (its reconstruction beta-NLL weighted, its KLs warmed up), the reward NLL on
    detached latents and the L1 on the base matrices; the "elbo" metric is the unweighted one. batch:
    x (B,T,D), u (B,T,U) model-aligned, a (B,T,U) the action flown after each step, goal (B,T,G) features,
    r (B,T) rewards. Returns (loss, metrics)."""
    x, u = batch["x"], batch["u"]
    steps = x.shape[1]
    out = model.filter.run(x, u)
    decoded = model.decoder(out["z"])
    nll = gaussian_nll(x, *decoded)  # once, for both the plain and the weighted reconstruction
    per_window = {
        "reconstruction": nll.sum((1, 2)),
        "reconstruction_weighted": (beta_weights(decoded[1], weights.nll_beta) * nll).sum((1, 2)),
        "kl_h": kl_normal(*out["h"], torch.zeros_like(out["h"][0]), torch.ones_like(out["h"][1])).sum(-1),
    }
    z = out["z"].detach()
    if model.cfg.reward_head == "readout":
        feat = model.reward(z)
        r_mean = model.reward_mean(z, batch["a"], batch["goal"], feat)
        per_window["reward"] = readout_loss(feat, batch["truth"]).sum(1)
    else:
        r_mean, r_var = model.reward_dist(z, batch["a"], batch["goal"])
        per_window["reward"] = gaussian_nll(batch["r"], r_mean, r_var).sum(1)
    terms = {k: v.mean() / steps for k, v in per_window.items()}
    penalised = {}
    for name in ("z", "s"):
        kl_step = kl_normal(*out[f"{name}_post"], *out[f"{name}_prior"]).sum(-1).mean(0)  # (T-1,)
        terms[f"kl_{name}"] = kl_step.sum() / steps
        penalised[name] = kl_step.clamp(min=weights.free_nats).sum() / steps
    terms["base_l1"] = model.filter.A.abs().sum() + model.filter.B.abs().sum()
    loss = (
        weights.reconstruction * terms["reconstruction_weighted"]
        + kl_scale * (weights.kl_z * penalised["z"] + weights.kl_s * penalised["s"] + weights.kl_h * terms["kl_h"])
        + weights.reward * terms["reward"]
        + weights.base_l1 * terms["base_l1"]
    )
    metrics = {k: v.detach() for k, v in terms.items()}
    metrics["elbo"] = -(terms["reconstruction"] + terms["kl_z"] + terms["kl_s"] + terms["kl_h"]).detach()
    metrics["reward_mse"] = ((r_mean - batch["r"]) ** 2).mean().detach()
    return loss, metrics


@torch.no_grad()
def prediction_errors(model: VLD, x: Tensor, u: Tensor, horizons: tuple[int, ...] = (1, 10)) -> dict[str, float]:
    """Mean squared error (normalised units) of k-step open-loop predictions of the decoded mean, started from
    the filtered mean at every step of the windows and driven by the recorded controls."""
    out = model.filter.run(x, u, mean_only=True)
    errors = {}
    for k in horizons:
        n = x.shape[1] - k
        if n <= model.cfg.init_window:
            continue
        z = out["z"][:, :n].flatten(0, 1)
        s = out["s"][:, :n].flatten(0, 1)
        for i in range(k):
            z, s = model.filter.prior_step(z, s, u[:, i : i + n].flatten(0, 1), mean_only=True)
        pred = model.decoder(z)[0]
        errors[f"pred_{k}step_mse"] = float(((pred - x[:, k:].flatten(0, 1)) ** 2).mean())
    return errors
