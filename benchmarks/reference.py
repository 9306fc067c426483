"""Today's implementation before the speed work of issue 26, kept callable as the benchmarks' baseline: the
window filter as a loop of per-step `filter_step`s indexing each step out of the batch, and the z transition
as two einsums per step over all m bases (`z_trans_reference`). `reference_filter()` swaps them into
learner.model.vld.Filter for the duration of a `with` block. `autograd_scan()` keeps today's scan but lets
autograd differentiate it, instead of its hand-written backward.

    with reference_filter():
        model_loss(...)          # computed as the code of commit c8f1689 computed it
"""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import Tensor

from learner.model import scan
from learner.model.vld import VAR_CEIL, VAR_FLOOR, Filter, fuse, sample


def z_trans_reference(self: Filter, z: Tensor, s_next: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
    alpha = torch.sigmoid(self.alpha(s_next))
    az = torch.einsum("bm,bmi->bi", alpha, torch.einsum("mij,bj->bmi", self.A, z))
    bu = torch.einsum("bm,bmi->bi", alpha, torch.einsum("mij,bj->bmi", self.B, u))
    var = (alpha @ F.softplus(self.C) + VAR_FLOOR).clamp(max=VAR_CEIL)
    return (z + az + bu if self.cfg.residual else az + bu), var


def prior_step_reference(self: Filter, z, s, u, generator=None, mean_only=False, trans=None):
    s_mean, s_var = self.s_prior(z, s, u)
    s_next = s_mean if mean_only else sample(s_mean, s_var, generator)
    z_mean, z_var = z_trans_reference(self, z, s_next, u)
    return (z_mean if mean_only else sample(z_mean, z_var, generator)), s_next


def filter_step_reference(self: Filter, z, s, u, meas, mean_only=False):
    mz, vz, ms, vs = meas
    s_prior = self.s_prior(z, s, u)
    s_post = fuse(*s_prior, ms, vs)
    s_next = s_post[0] if mean_only else sample(*s_post)
    z_prior = z_trans_reference(self, z, s_next, u)
    z_post = fuse(*z_prior, mz, vz)
    z_next = z_post[0] if mean_only else sample(*z_post)
    return {"z": z_next, "s": s_next, "z_post": z_post, "z_prior": z_prior, "s_post": s_post, "s_prior": s_prior}


def run_reference(self: Filter, x: Tensor, u: Tensor, mean_only: bool = False) -> dict[str, Tensor]:
    u = u.clamp(-1.0, 1.0)
    h_mean, h_var = self.initial(x[:, : self.cfg.init_window], u[:, : self.cfg.init_window])
    z, s = self.start(h_mean if mean_only else sample(h_mean, h_var))
    meas = self.measure(x)
    zs, ss, steps = [z], [s], []
    for t in range(1, x.shape[1]):
        step = filter_step_reference(self, z, s, u[:, t - 1], tuple(m[:, t] for m in meas), mean_only)
        z, s = step["z"], step["s"]
        zs.append(z)
        ss.append(s)
        steps.append(step)
    out = {"z": torch.stack(zs, 1), "s": torch.stack(ss, 1), "h": (h_mean, h_var)}
    for key in ("z_post", "z_prior", "s_post", "s_prior"):
        out[key] = tuple(torch.stack([st[key][i] for st in steps], 1) for i in range(2))
    return out


@contextlib.contextmanager
def reference_filter():
    """Filter.run, prior_step and filter_step as they were computed before the speed work."""
    saved = Filter.run, Filter.prior_step, Filter.filter_step
    Filter.run, Filter.prior_step, Filter.filter_step = run_reference, prior_step_reference, filter_step_reference
    try:
        yield
    finally:
        Filter.run, Filter.prior_step, Filter.filter_step = saved


@contextlib.contextmanager
def autograd_scan():
    """Filter.run's scan differentiated by autograd through the same forward (learner.model.scan.forward),
    in place of its hand-written backward (FilterScan): what the hand-written backward gained."""
    saved = scan.FilterScan.apply
    scan.FilterScan.apply = lambda shape, z, s, *t: scan.forward(shape, z, s, t[:6], t[6:])
    try:
        yield
    finally:
        scan.FilterScan.apply = saved


class ModuleNets:
    """The controller's batch-1 filter step and readout as they ran before the speed work: through the modules
    (Filter.filter_step, the readout), each call through nn.Module's machinery. (The policy's own MLP now runs
    through vld.sequential in both.)"""

    def __init__(self, filt: Filter, readout):
        self.filt, self.readout_module = filt, readout

    def filter_step(self, z, s, u, x):
        step = filter_step_reference(self.filt, z, s, u, self.filt.measure(x), mean_only=True)
        return step["z"], step["s"]

    def readout(self, z):
        return self.readout_module(z)


def reference_controller(ctrl):
    """The LearntController `ctrl`, stepping as before the speed work (ModuleNets, goal features every step)."""
    from learner.model.inputs import goal_features

    ctrl.nets = ModuleNets(ctrl.filter, ctrl.readout)
    ctrl._goal_features = lambda goal: torch.from_numpy(goal_features(goal, ctrl.data.goal_scale))[None]
    return ctrl
