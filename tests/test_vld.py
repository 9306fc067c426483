"""The latent dynamics model: properties of the Gaussian fusion and KL, a finite filter for wild inputs, and a
learnt filter that approaches the Kalman filter on a linear-Gaussian system."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from learner.model.reward import reward
from learner.model.vld import VLD, Filter, VLDConfig, fuse, readout_reward, relative_goal, truth_features
from learner.training.losses import LossWeights, beta_weights, gaussian_nll, kl_normal, model_loss

pytestmark = pytest.mark.usefixtures("one_thread")


means = st.floats(-1e3, 1e3, allow_nan=False)
variances = st.floats(1e-4, 1e4, allow_nan=False)
pairs = st.tuples(means, variances, means, variances)


def t64(*values: float) -> list[torch.Tensor]:
    return [torch.tensor([v], dtype=torch.float64) for v in values]


@settings(max_examples=200, deadline=None)
@given(pairs)
def test_fused_mean_lies_between_and_fused_variance_is_at_most_each(p):
    m1, v1, m2, v2 = t64(*p)
    m, v = fuse(m1, v1, m2, v2)
    lo, hi = torch.minimum(m1, m2), torch.maximum(m1, m2)
    tol = 1e-9 * (1 + hi.abs())
    assert lo - tol <= m <= hi + tol
    assert v <= v1 * (1 + 1e-12) and v <= v2 * (1 + 1e-12)


@settings(max_examples=200, deadline=None)
@given(pairs)
def test_fusion_is_symmetric(p):
    m1, v1, m2, v2 = t64(*p)
    a, b = fuse(m1, v1, m2, v2), fuse(m2, v2, m1, v1)
    torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(pairs, st.lists(st.floats(-50, 50), min_size=3, max_size=3))
def test_fusion_is_the_normalised_product_of_the_densities(p, xs):
    """N(x; m1, v1) N(x; m2, v2) = N(m1; m2, v1 + v2) N(x; m, v) for every x: the ratio is x-independent."""
    m1, v1, m2, v2 = t64(*p)
    m, v = fuse(m1, v1, m2, v2)
    x = torch.tensor(xs, dtype=torch.float64)
    log_product = -gaussian_nll(x, m1, v1) - gaussian_nll(x, m2, v2)
    log_normaliser = -gaussian_nll(m1, m2, v1 + v2)
    torch.testing.assert_close(log_product, log_normaliser - gaussian_nll(x, m, v), rtol=1e-9, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.tuples(st.floats(-3, 3), st.floats(0.05, 5), st.floats(-3, 3), st.floats(0.05, 5)))
def test_analytic_kl_matches_monte_carlo_and_is_non_negative(p):
    mq, vq, mp, vp = t64(*p)
    kl = kl_normal(mq, vq, mp, vp)
    gen = torch.Generator().manual_seed(0)
    z = mq + vq.sqrt() * torch.randn(200_000, generator=gen, dtype=torch.float64)
    log_ratio = gaussian_nll(z, mp, vp) - gaussian_nll(z, mq, vq)
    stderr = float(log_ratio.std()) / math.sqrt(len(z))
    assert float(kl) >= 0.0
    assert abs(float(kl) - float(log_ratio.mean())) < 5 * stderr + 1e-4
    assert float(kl_normal(mq, vq, mq, vq)) == pytest.approx(0.0, abs=1e-12)


TINY = VLDConfig(z_dim=4, s_dim=3, bases=3, hidden=(16,), init_window=3, h_dim=4)


@pytest.mark.parametrize("encoder", ["mlp", "rnn"])
@settings(max_examples=30, deadline=None)
@given(
    x=st.lists(st.floats(-3e38, 3e38, allow_nan=False, allow_infinity=False), min_size=6 * 2, max_size=6 * 2),
    u=st.lists(st.floats(-3e38, 3e38, allow_nan=False, allow_infinity=False), min_size=6, max_size=6),
)
def test_the_filter_stays_finite_for_extreme_finite_inputs(encoder, x, u):
    torch.manual_seed(0)
    filt = Filter(VLDConfig(**{**TINY.__dict__, "init_encoder": encoder}), obs_dim=2, act_dim=1)
    out = filt.run(
        torch.tensor(x, dtype=torch.float32).view(1, 6, 2), torch.tensor(u, dtype=torch.float32).view(1, 6, 1)
    )
    for key in ("z", "s"):
        assert torch.isfinite(out[key]).all(), key
    for key in ("z_post", "z_prior", "s_post", "s_prior"):
        assert all(torch.isfinite(t).all() for t in out[key]), key
        assert (out[key][1] > 0).all(), key


# ---------------------------------------------------------------------------------------------------------
# Against a Kalman filter: a damped point mass, position observed with noise, velocity hidden.

DT, SIGMA_R = 0.1, 0.1
A_TRUE = np.array([[1.0, DT], [0.0, 0.95]])
B_TRUE = np.array([0.0, 0.1])
Q_TRUE = np.diag([1e-5, 1e-3])


def simulate(rng: np.random.Generator, n: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    xs, us = np.zeros((n, steps, 1), np.float32), np.zeros((n, steps, 1), np.float32)
    s = np.stack([rng.uniform(-0.5, 0.5, n), rng.normal(0, 0.1, n)], 1)
    u = np.zeros(n)
    for t in range(steps):
        xs[:, t, 0] = s[:, 0] + rng.normal(0, SIGMA_R, n)
        u = np.clip(0.8 * u + 0.5 * rng.normal(0, 1, n), -1, 1)
        us[:, t, 0] = u  # us[:, t] drives step t -> t+1, as u_t does in the model
        s = s @ A_TRUE.T + np.outer(u, B_TRUE) + rng.multivariate_normal([0, 0], Q_TRUE, n)
    return xs, us


def kalman(xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """Posterior means (n, T, 2) of the exact Kalman filter for the system above."""
    n, steps, _ = xs.shape
    h = np.array([1.0, 0.0])
    m, p = np.zeros((n, 2)), np.diag([1 / 12, 0.01])
    out = np.zeros((n, steps, 2))
    for t in range(steps):
        if t > 0:
            m, p = m @ A_TRUE.T + np.outer(us[:, t - 1, 0], B_TRUE), A_TRUE @ p @ A_TRUE.T + Q_TRUE
        gain = p @ h / (h @ p @ h + SIGMA_R**2)
        m = m + np.outer(xs[:, t, 0] - m @ h, gain)
        p = p - np.outer(gain, h) @ p
        out[:, t] = m
    return out


def test_the_learnt_filter_approaches_the_kalman_filter():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = VLDConfig(z_dim=4, s_dim=2, bases=2, hidden=(32,), init_window=4, h_dim=4)
    model = VLD(cfg, obs_dim=1, act_dim=1, goal_dim=1)
    opt = torch.optim.Adam(model.parameters(), 1e-2)
    xs, us = (torch.from_numpy(a) for a in simulate(rng, 2000, 20))
    for it in range(500):
        idx = torch.from_numpy(rng.integers(0, len(xs), 32))
        batch = {"x": xs[idx], "u": us[idx], "a": us[idx], "goal": torch.zeros(32, 20, 1), "r": torch.zeros(32, 20)}
        # The plain ELBO: with one observed dimension the beta-NLL weighting has nothing to balance.
        loss, _ = model_loss(model, batch, LossWeights(nll_beta=0.0), kl_scale=min(1.0, (it + 1) / 100))
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    xs_test, us_test = simulate(np.random.default_rng(1), 200, 20)
    kf = kalman(xs_test, us_test)[:, 5:]
    with torch.no_grad():
        out = model.filter.run(torch.from_numpy(xs_test), torch.from_numpy(us_test), mean_only=True)
        decoded = model.decoder(out["z"])[0].numpy()[:, 5:, 0]
    # The raw measurement is what a filter that ignores its dynamics would report.
    err_learnt = np.mean((decoded - kf[..., 0]) ** 2)
    err_raw = np.mean((xs_test[:, 5:, 0] - kf[..., 0]) ** 2)
    assert err_learnt < 0.5 * err_raw, (err_learnt, err_raw)
    # The hidden velocity is linearly readable from z, as the Kalman filter estimates it.
    z = np.c_[out["z"][:, 5:].reshape(-1, cfg.z_dim).numpy(), np.ones(200 * 15)]
    v = kf[..., 1].reshape(-1)
    coef, *_ = np.linalg.lstsq(z, v, rcond=None)
    assert 1 - np.mean((z @ coef - v) ** 2) / np.var(v) > 0.8


def test_beta_nll_weights_follow_the_variance_carry_no_gradient_and_average_one():
    var = torch.tensor([[1e-4, 1e-2], [1.0, 4e-2]], requires_grad=True)
    w = beta_weights(var, 0.5)
    assert not w.requires_grad
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    torch.testing.assert_close(w / w[0, 0], (var.detach() / 1e-4) ** 0.5)
    torch.testing.assert_close(beta_weights(var, 0.0), torch.ones(2, 2))


def test_free_nats_stop_penalising_a_kl_below_them():
    torch.manual_seed(0)
    model = VLD(TINY, obs_dim=2, act_dim=1, goal_dim=1)
    batch = {"x": torch.randn(4, 6, 2), "u": torch.randn(4, 6, 1), "a": torch.zeros(4, 6, 1),
             "goal": torch.zeros(4, 6, 1), "r": torch.zeros(4, 6)}  # fmt: skip
    losses = {}
    for w in (0.0, 1.0, 5.0):
        weights = LossWeights(kl_z=w, kl_s=w, free_nats=1e3)
        torch.manual_seed(1)
        losses[w], metrics = model_loss(model, batch, weights, kl_scale=1.0)
    # Every per-step KL sits far below 1000 free nats: the KL weights only add a constant, 1000 nats a step.
    assert 0 < metrics["kl_z"] < 1e3
    per_unit = 2 * 1e3 * 5 / 6  # (kl_z + kl_s) x 5 transitions / 6 steps
    torch.testing.assert_close(losses[1.0] - losses[0.0], torch.tensor(per_unit))
    torch.testing.assert_close(losses[5.0] - losses[0.0], torch.tensor(5 * per_unit))


def test_the_readout_reward_is_the_papers_reward_of_the_read_out_truth() -> None:
    rng = np.random.default_rng(0)
    pos, vel, yaw = rng.uniform(-1, 1, (50, 3)), rng.uniform(-1, 1, (50, 3)), rng.uniform(-3, 3, 50)
    goal_pos, goal_yaw, acts = rng.uniform(-1, 1, (50, 3)), rng.uniform(-3, 3, 50), rng.uniform(-1, 1, (50, 8, 4))
    truth = torch.tensor(np.concatenate([pos, vel, yaw[:, None]], 1))
    goal = torch.tensor(np.concatenate([goal_pos / 2.0, np.cos(goal_yaw)[:, None], np.sin(goal_yaw)[:, None]], 1))
    for yaw_enabled in (False, True):
        got = readout_reward(truth_features(truth), torch.tensor(acts).float().flatten(1), goal.float(), 2.0, 1.0,
                             yaw_enabled)  # fmt: skip
        want = reward(pos, goal_pos, yaw, goal_yaw, vel, acts, yaw_enabled)
        np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-5)


def test_relative_goal_by_hand_facing_north() -> None:
    # Facing north (cage yaw 90 deg), a goal 1 m north and 0.5 m up is straight ahead and above; a velocity
    # to the east is to the drone's right (-y in its FLU heading frame).
    feat = torch.tensor([[0.2, 0.3, 1.0, 0.4, 0.0, 0.1, 0.0, 1.0]])
    goal = torch.tensor([[0.2 / 2.0, 1.3 / 2.0, 1.5 / 2.0, 1.0, 0.0]])
    np.testing.assert_allclose(relative_goal(feat, goal, 2.0)[0].numpy(), [1.0, 0.0, 0.5, 0.0, -0.4, 0.1], atol=1e-6)
    # With the yaw: the goal faces east (yaw 0), a quarter turn clockwise from the drone's heading.
    np.testing.assert_allclose(relative_goal(feat, goal, 2.0, yaw=True)[0, 6:].numpy(), [0.0, -1.0], atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(0.2, 3.0))
def test_relative_yaw_is_the_wrapped_yaw_error(yaw: float, goal_yaw: float, norm: float) -> None:
    # The readout's (cos, sin) need not be a unit vector; the error is that of its direction.
    feat = torch.tensor([[0.0] * 6 + [norm * np.cos(yaw), norm * np.sin(yaw)]], dtype=torch.float64)
    goal = torch.tensor([[0.0, 0.0, 0.5, np.cos(goal_yaw), np.sin(goal_yaw)]], dtype=torch.float64)
    c, s = relative_goal(feat, goal, 2.0, yaw=True)[0, 6:].numpy()
    want = (goal_yaw - yaw + np.pi) % (2 * np.pi) - np.pi
    assert abs(np.angle(np.exp(1j * (np.arctan2(s, c) - want)))) < 1e-9
    assert abs(np.hypot(c, s) - 1.0) < 1e-9
