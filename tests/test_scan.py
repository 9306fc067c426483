"""The window filter's hand-written backward (learner/model/scan.py) against autograd: `gradcheck` in float64 on
small sizes, sampled and mean-only, residual and not; and at the presets' sizes in float32, every input's and
weight's gradient against autograd through the same forward."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from learner.model import scan
from learner.model.inputs import ACT_DIM, GOAL_DIM
from learner.model.vld import VLD
from learner.training.synthetic import flights
from learner.training.train import load_config
from learner.training.windows import Windows


def inputs(steps: int, batch: int, nz: int, ns: int, nu: int, m: int, hidden: tuple[int, ...], dtype, seed: int):
    """Random state, per-step inputs and weights of a scan, every one but the controls needing a gradient."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *shape, scale=1.0: torch.randn(*shape, generator=g, dtype=dtype) * scale  # noqa: E731
    pos = lambda *shape: torch.rand(*shape, generator=g, dtype=dtype) + 0.5  # noqa: E731  (precisions)
    h = hidden[0] if hidden else 2 * ns
    steps_ = [r(steps, batch, h), r(steps, batch, nu), pos(steps, batch, nz), r(steps, batch, nz),
              pos(steps, batch, ns), r(steps, batch, ns)]  # fmt: skip
    widths = [*hidden, 2 * ns]
    layers = [t for a, b in itertools.pairwise(widths) for t in (r(b, a, scale=0.3), r(b, scale=0.1))]
    weights = [r(ns + nz, h, scale=0.3), r(m, ns, scale=0.3), r(m, scale=0.1), r(nz + nu, m * nz, scale=0.1),
               pos(m, nz), *layers]  # fmt: skip
    state = [r(batch, nz), r(batch, ns)]
    for t in [*state, *steps_, *weights]:
        t.requires_grad_(True)
    steps_[1].requires_grad_(False)  # the controls are data
    return state, steps_, weights


@pytest.mark.parametrize("mean_only", [False, True])
@pytest.mark.parametrize("residual", [True, False])
def test_the_hand_written_backward_passes_gradcheck(mean_only, residual):
    state, steps, weights = inputs(4, 3, 4, 3, 2, 2, (5,), torch.float64, seed=1)
    shape = scan.Shape(bases=2, residual=residual, var_shift=-0.3, mean_only=mean_only)

    def run(*tensors):
        torch.manual_seed(0)  # the same noise at every call
        return scan.FilterScan.apply(shape, *tensors)

    assert torch.autograd.gradcheck(run, (*state, *steps, *weights), eps=1e-6, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("hidden", [(), (6,), (6, 5)])
def test_any_depth_of_the_s_network_passes_gradcheck(hidden):
    state, steps, weights = inputs(3, 2, 3, 2, 2, 3, hidden, torch.float64, seed=2)  # (): one linear layer
    shape = scan.Shape(bases=3, residual=True, var_shift=0.1, mean_only=False)

    def run(*tensors):
        torch.manual_seed(0)
        return scan.FilterScan.apply(shape, *tensors)

    assert torch.autograd.gradcheck(run, (*state, *steps, *weights), eps=1e-6, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("config, preset", [("mocapvel", "default"), ("mocapvel", "paper"), ("mocap", "default")])
def test_at_the_presets_sizes_every_gradient_is_autograds_through_the_same_forward(config, preset):
    """The model's own scan inputs (Filter.run's), one backward by hand and one by autograd, float32."""
    cfg = load_config(config, preset)
    torch.manual_seed(0)
    windows = Windows(flights(2, steps=120), cfg.data)
    model = VLD(cfg.vld, windows.x[0].shape[1], ACT_DIM, GOAL_DIM)
    batch = {k: torch.from_numpy(v) for k, v in windows.sample(8, np.random.default_rng(0)).items()}
    captured = {}
    apply = scan.FilterScan.apply

    def capture(shape, *tensors):
        captured["args"] = (shape, *tensors)
        return apply(shape, *tensors)

    scan.FilterScan.apply = capture
    try:
        model.filter.run(batch["x"], batch["u"])
    finally:
        scan.FilterScan.apply = apply
    shape, z, s, *tensors = captured["args"]
    leaves = [t.detach().requires_grad_(t.requires_grad) for t in (z, s, *tensors)]
    weights = torch.Generator()

    def backward(fn) -> list[torch.Tensor]:
        torch.manual_seed(5)
        outs = fn(*leaves)
        loss = sum((o * torch.randn(o.shape, generator=weights.manual_seed(i))).sum() for i, o in enumerate(outs))
        return torch.autograd.grad(loss, [t for t in leaves if t.requires_grad])

    by_hand = backward(lambda *t: apply(shape, *t))
    by_autograd = backward(lambda z, s, *t: scan.forward(shape, z, s, tuple(t[:6]), tuple(t[6:])))
    assert len(by_hand) == len(by_autograd) == sum(t.requires_grad for t in leaves)
    for a, b in zip(by_hand, by_autograd, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


def test_the_controls_take_no_gradient():
    state, steps, weights = inputs(2, 2, 3, 2, 2, 2, (4,), torch.float64, seed=4)
    steps[1].requires_grad_(True)
    with pytest.raises(ValueError, match="controls"):
        scan.FilterScan.apply(scan.Shape(2, True, 0.0, True), *state, *steps, *weights)
