"""The window filter's scan (`Filter.run`'s loop over the steps) with a backward written out by hand.

The forward is `Filter.filter_step`'s arithmetic, step by step: the s prior from the s network, fused with
q_meas(s_t | x_t), sampled; alpha_t from s_t; the z prior (z +) A_t z + B_t u with variance C_t, fused with
q_meas(z_t | x_t), sampled. It draws the same noise in the same order. What does not depend on the state
comes in precomputed for every step, time-major (T-1, B, .): the controls' share of the s network's first
layer (`fu`), and the measurements' precisions and precision-weighted means. Every base's A^(i) z + B^(i) u
is one matrix product a step, of (z, u) with A and B stacked (`ab_flat`): computing every B^(i) u for the
whole window at once would write, and its gradient read, a window-sized (T-1, B, m z) tensor, and on a CPU
the fresh memory's page faults cost more than the products (speed.md, section 9).

Why a hand-written backward: autograd records some fifty nodes a step and computes every layer's weight
gradient once a step, from a 64-row batch. Here the backward walks the steps once, back to front, for the
gradients of the state and of the per-step inputs only, and then computes each weight's gradient in one
matrix product over all the steps' rows (A and B's is summed step by step, while each step's rows are in
cache; docs/experiments/speed.md, section 9). The gradients are autograd's
to float rounding (tests/test_scan.py checks them in float64 with `gradcheck`, and against autograd).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

VAR_FLOOR = 1e-5  # every variance's floor and cap, here and in learner.model.vld
VAR_CEIL = 1e4


@dataclass(frozen=True)
class Shape:
    """What the scan needs to know besides its tensors."""

    bases: int  # m
    residual: bool  # the z mean is z + A_t z + B_t u (True) or A_t z + B_t u
    var_shift: float  # the s network's inverse-softplus variance shift (GaussianMLP.var_shift)
    mean_only: bool  # the posterior means instead of samples


class Kept(NamedTuple):
    """One step's values that its backward reads."""

    x0: Tensor  # the s network's state input, cat(s_{t-1}, z_{t-1})
    inputs: list[Tensor]  # each later layer's input (a ReLU's output)
    x: Tensor  # the s prior's raw variance, shifted
    pp: Tensor  # its precision
    spv: Tensor
    sm: Tensor
    eps_s: Tensor | None
    s_new: Tensor
    alpha: Tensor
    per: Tensor  # (B, m, Z): every base's A^(i) z + B^(i) u
    qp: Tensor  # the z prior's precision
    zpv: Tensor
    zm: Tensor
    eps_z: Tensor | None
    zu: Tensor  # cat(z_{t-1}, u_{t-1})


def forward(shape: Shape, z: Tensor, s: Tensor, steps: tuple[Tensor, ...], weights: tuple[Tensor, ...],
            keep: list | None = None) -> tuple[Tensor, ...]:  # fmt: skip
    """The filter over the window: `steps` = (fu, u, pz, wz, ps, ws), each (T-1, B, .); `weights` =
    (first_sz, alpha_w, alpha_b, ab_flat, c, then each later layer of the s network as weight, bias). Returns
    the time-stacked (T-1, B, .) z, s, z posterior mean and variance, z prior mean and variance, s posterior
    mean and variance, s prior mean and variance. `keep`: a list that collects each step's `Kept`."""
    fu, u, pz, wz, ps, ws = steps
    first_sz, alpha_w, alpha_b, ab_flat, c, *layers = weights
    pairs = list(zip(layers[::2], layers[1::2], strict=True))
    m, nz = shape.bases, z.shape[-1]
    outs = [[] for _ in range(10)]
    for t in range(fu.shape[0]):
        # p(s_t | s_{t-1}, z_{t-1}, u_{t-1}): the s network, its first layer's control share precomputed.
        x0 = torch.cat([s, z], -1)
        h = torch.addmm(fu[t], x0, first_sz)
        inputs = []
        for w, b in pairs:
            h = h.relu()
            inputs.append(h)
            h = F.linear(h, w, b)
        sm, raw = h.chunk(2, dim=-1)
        x = raw + shape.var_shift
        sv = (F.softplus(x) + VAR_FLOOR).clamp(max=VAR_CEIL)
        # fused with q_meas(s_t | x_t) (vld.fuse, the measurement's side precomputed), then sampled
        pp = 1.0 / sv
        spv = 1.0 / (pp + ps[t])
        spm = spv * (sm * pp + ws[t])
        eps_s = None if shape.mean_only else torch.randn(spm.shape, dtype=spm.dtype, device=spm.device)
        s_new = spm if eps_s is None else spm + spv.sqrt() * eps_s
        # p(z_t | z_{t-1}, s_t, u_{t-1}) (vld.Transition.step), fused with q_meas(z_t | x_t), sampled
        alpha = torch.sigmoid(F.linear(s_new, alpha_w, alpha_b))
        zu = torch.cat([z, u[t]], -1)
        per = (zu @ ab_flat).view(-1, m, nz)
        delta = torch.bmm(alpha.unsqueeze(1), per).squeeze(1)
        zv = (alpha @ c + VAR_FLOOR).clamp(max=VAR_CEIL)
        zm = z + delta if shape.residual else delta
        qp = 1.0 / zv
        zpv = 1.0 / (qp + pz[t])
        zpm = zpv * (zm * qp + wz[t])
        eps_z = None if shape.mean_only else torch.randn(zpm.shape, dtype=zpm.dtype, device=zpm.device)
        z_new = zpm if eps_z is None else zpm + zpv.sqrt() * eps_z
        if keep is not None:
            keep.append(Kept(x0, inputs, x, pp, spv, sm, eps_s, s_new, alpha, per, qp, zpv, zm, eps_z, zu))
        z, s = z_new, s_new
        for lst, v in zip(outs, (z_new, s_new, zpm, zpv, zm, zv, spm, spv, sm, sv), strict=True):
            lst.append(v)
    return tuple(torch.stack(v) for v in outs)


def fused_sample_backward(g_sample: Tensor, g_mean: Tensor, g_var: Tensor, eps: Tensor | None, var: Tensor,
                          prior_mean: Tensor, prior_prec: Tensor, weighted: Tensor) -> tuple[Tensor, ...]:  # fmt: skip
    """Back through one step's fusion and sample: mean = var (prior_mean prior_prec + weighted), var = 1 /
    (prior_prec + meas_prec), sample = mean + sqrt(var) eps, given the gradients of the sample, the mean and the
    variance. Returns the gradients of prior_mean, prior_prec, weighted and meas_prec."""
    g_mean = g_mean + g_sample
    g_var = g_var if eps is None else g_var + g_sample * eps / (2 * var.sqrt())
    g_var = g_var + g_mean * (prior_mean * prior_prec + weighted)
    g_weighted = g_mean * var
    g_meas_prec = -g_var * var * var
    return g_weighted * prior_prec, g_weighted * prior_mean + g_meas_prec, g_weighted, g_meas_prec


class FilterScan(torch.autograd.Function):
    """`forward` with the backward below: FilterScan.apply(shape, z0, s0, n_steps, *steps, *weights)."""

    @staticmethod
    def forward(ctx, shape: Shape, z: Tensor, s: Tensor, *tensors: Tensor) -> tuple[Tensor, ...]:
        steps, weights = tensors[:6], tensors[6:]
        if ctx.needs_input_grad[4]:
            raise ValueError("the filter scan takes no gradient into the controls: they are data")
        keep: list = []
        outs = forward(shape, z, s, steps, weights, keep)
        ctx.shape, ctx.keep = shape, keep
        ctx.save_for_backward(*steps, *weights)
        return outs

    @staticmethod
    def backward(ctx, *grads: Tensor) -> tuple[Tensor | None, ...]:
        shape, keep = ctx.shape, ctx.keep
        saved = ctx.saved_tensors
        (fu, _, pz, wz, ps, ws), (first_sz, alpha_w, _, ab_flat, c, *layers) = saved[:6], saved[6:]
        g_z, g_s, g_zpm, g_zpv, g_zm, g_zv, g_spm, g_spv, g_sm, g_sv = grads
        ws_ = list(layers[::2])
        n_steps, ns = fu.shape[0], g_s.shape[-1]
        g_fu, g_pz, g_wz, g_ps, g_ws = (torch.empty_like(v) for v in (fu, pz, wz, ps, ws))
        g_ab = torch.zeros_like(ab_flat)  # summed step by step: the steps' (z, u) rows are in cache then
        a_flat = ab_flat[: g_z.shape[-1]]
        # Per-step gradients at each weight's output, for the weight gradients over all steps at the end.
        g_layer = [fu.new_empty(n_steps, fu.shape[1], w.shape[0]) for w in ws_]
        g_la = fu.new_empty(n_steps, fu.shape[1], alpha_w.shape[0])
        g_zvu = torch.empty_like(g_zv)
        carry_z, carry_s = torch.zeros_like(g_z[0]), torch.zeros_like(g_s[0])
        for t in reversed(range(n_steps)):
            _, inputs, x, pp, spv, sm, eps_s, _, alpha, per, qp, zpv, zm, eps_z, zu = keep[t]
            gzn, gsn = g_z[t] + carry_z, g_s[t] + carry_s
            # z_t sampled from the z prior (zm, 1 / qp) fused with q_meas; qp = 1 / zv
            g_fused, g_qp, g_wz[t], g_pz[t] = fused_sample_backward(gzn, g_zpm[t], g_zpv[t], eps_z, zpv, zm, qp, wz[t])
            gzv = g_zv[t] - g_qp * qp * qp
            # zv = clamp(alpha C + floor); zm = (z +) sum_i alpha_i (A_i z + B_i u)
            g_zvu[t] = gzvu = gzv * (alpha @ c + VAR_FLOOR <= VAR_CEIL)
            gzm = g_zm[t] + g_fused
            galpha = gzvu @ c.t() + (per * gzm.unsqueeze(1)).sum(-1)  # a batched product is slower here
            gper = (alpha.unsqueeze(-1) * gzm.unsqueeze(1)).flatten(1)
            g_ab.addmm_(zu.t(), gper)
            gz_in = gper @ a_flat.t()
            if shape.residual:
                gz_in = gz_in + gzm
            # alpha = sigmoid(W s_t + b)
            g_la[t] = gla = galpha * alpha * (1 - alpha)
            gsn = gsn + gla @ alpha_w
            # s_t sampled from the s prior (sm, 1 / pp) fused with q_meas; pp = 1 / sv
            g_fused, g_pp, g_ws[t], g_ps[t] = fused_sample_backward(gsn, g_spm[t], g_spv[t], eps_s, spv, sm, pp, ws[t])
            gsv = g_sv[t] - g_pp * pp * pp
            # sv = clamp(softplus(raw + shift) + floor); softplus' = sigmoid (the identity above its threshold)
            graw = gsv * (F.softplus(x) + VAR_FLOOR <= VAR_CEIL) * torch.where(x > 20, 1.0, torch.sigmoid(x))
            g = torch.cat([g_sm[t] + g_fused, graw], -1)
            for k in reversed(range(len(ws_))):
                g_layer[k][t] = g
                g = (g @ ws_[k]) * (inputs[k] > 0)  # through the layer, then its input's ReLU
            g_fu[t] = g
            gx0 = g @ first_sz.t()
            carry_s, carry_z = gx0[:, :ns], gx0[:, ns:] + gz_in
        rows = lambda v: v.reshape(-1, v.shape[-1])  # noqa: E731  (T-1, B, .) -> (T-1 * B, .)
        stacked = lambda name: rows(torch.stack([getattr(k, name) for k in keep]))  # noqa: E731
        g_first = stacked("x0").t() @ rows(g_fu)
        g_layers = []
        for k in range(len(ws_)):
            h_in = rows(torch.stack([kept.inputs[k] for kept in keep]))
            g_layers += [rows(g_layer[k]).t() @ h_in, rows(g_layer[k]).sum(0)]
        g_alpha_w, g_alpha_b = rows(g_la).t() @ stacked("s_new"), rows(g_la).sum(0)
        g_c = stacked("alpha").t() @ rows(g_zvu)
        return (None, carry_z, carry_s, g_fu, None, g_pz, g_wz, g_ps, g_ws, g_first, g_alpha_w, g_alpha_b, g_ab, g_c,
                *g_layers)  # fmt: skip
