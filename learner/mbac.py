"""Model-based actor-critic: the paper's section "Learning a Controller" and Algorithm "Model-based Actor-Critic".

Rollouts of H steps are imagined in the latent model from random filtered states of real windows (detached,
so the agent never shapes the filter). The state the agent sees is (z_t, s_t): the paper subsumes both into
"z". The policy also sees the two committed actions, because the loop flies each action one interval after
it is chosen (the augmented MDP of the paper's "Environment" section); it outputs the next interval's 8
sub-actions, tanh-squashed and scaled. The paper's 54 ms moving average is not here: the onboard loop applies
it after the controller (learner.control.CommandShaper) and records the actions before it, so the smoothing
is part of the plant the model learns from the recorded data.

  policy objective  J = sum_{i<H} gamma^i r(z_{t+i}, a_{t+i}, goal) + gamma^H V(z_{t+H}, c_{t+H}, goal)
  value target      y = the same sum with the target network V', regressed by V(z_t, c_t, goal)

with c_t the committed actions (a_{t-1}, a_t): the value sees them for the same reason the policy does.

The actor's gradient flows through the model and the critic, but only the policy's parameters receive it
(torch.autograd.grad over the policy's parameters alone); the critic learns from detached rollouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from learner.episode import CHANNELS, SUB_ACTIONS
from learner.vld import VLD, Filter, kl_normal, mlp


@dataclass
class AgentConfig:
    hidden: tuple[int, ...] = (128, 128)  # policy (tanh) and value (ReLU) MLPs
    horizon: int = 10  # H, imagined steps (the paper: 3 to 10)
    gamma: float = 0.95
    batch: int = 128  # imagined rollouts per update; one batch serves the policy and the value (both 128)
    policy_lr: float = 1e-3  # the paper: 1e-4 over days of GPU training; 1e-3 fits a CPU's hour
    value_lr: float = 3e-4
    target_rate: float = 1e-3  # alpha_phi' of the target value network
    # roll, pitch, yaw, throttle limits: the range the PID exploration flew (18 degrees of tilt is 0.82 of the
    # 22-degree roll and pitch limit; its throttle stays within 0.4). Outside it the model has no data, and a
    # policy allowed there learnt to exploit the model's guesses (full throttle that "flew sideways").
    action_scale: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 0.4)
    min_std: float = 1e-3
    # Distinct values per channel in an interval's 8 sub-actions, each held for 8 / knots of them (8: the
    # paper's free sub-actions). The model learns from PID flights that hold one command per interval; with
    # 8 free sub-actions the policy found +-0.8 patterns alternating every 9 ms, which the 54 ms command
    # average turns into nothing while the model, never having seen them, predicted something. Saturated, the
    # policy then had no gradient left and stopped steering.
    knots: int = 1
    # KL(pi || N(0, 1)) per action dimension, before the squashing, added to the actor loss with this weight
    # (the reference code's 1/100). Without it the policy's means ran far into the tanh's flat tails: a
    # bang-bang controller that oscillated about the goal, with no gradient left to learn a gentler one.
    prior_weight: float = 0.01
    # Share of the controller phase's imagined rollouts whose goal lies within data.near_goal_m of the start
    # (the rest: uniform in the goal box). Uniform goals are mostly a metre away, where the squared-distance
    # reward's gradients are the largest, and the last 30 cm then got too little of the actor's loss.
    near_goal_fraction: float = 0.0


class Policy(nn.Module):
    """pi(a_{t+1} | z_t, s_t, a_{t-1}, a_t, goal): a diagonal Gaussian, reparameterised, tanh-squashed."""

    def __init__(self, state_dim: int, goal_dim: int, cfg: AgentConfig):
        super().__init__()
        if cfg.knots not in (1, 2, 4, 8):
            raise ValueError(f"agent knots={cfg.knots!r}: must divide the {SUB_ACTIONS} sub-actions (1, 2, 4, 8)")
        self.cfg = cfg
        n_act = SUB_ACTIONS * len(CHANNELS)
        self.net = mlp(state_dim + 2 * n_act + goal_dim, 2 * cfg.knots * len(CHANNELS), cfg.hidden, act=nn.Tanh)
        self.register_buffer("scale", torch.tensor(cfg.action_scale, dtype=torch.float32))

    def distribution(self, state: Tensor, committed: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and std of the Gaussian before the squashing, (B, knots * 4) each."""
        mean, raw_std = self.net(torch.cat([state, committed.flatten(1), goal], -1)).chunk(2, -1)
        return mean, F.softplus(raw_std) + self.cfg.min_std

    def forward(
        self,
        state: Tensor,
        committed: Tensor,
        goal: Tensor,
        generator: torch.Generator | None = None,
        deterministic: bool = False,
    ) -> Tensor:
        """state (B, S), committed (B, 2, 8, 4), goal (B, G) -> the next interval's sub-actions (B, 8, 4)."""
        mean, std = self.distribution(state, committed, goal)
        pre = mean if deterministic else mean + std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype,
                                                                 device=mean.device)  # fmt: skip
        return self.squash(pre)

    def squash(self, pre: Tensor) -> Tensor:
        knots = torch.tanh(pre).view(-1, self.cfg.knots, len(CHANNELS)) * self.scale
        return knots.repeat_interleave(SUB_ACTIONS // self.cfg.knots, dim=1)


class Value(nn.Module):
    """V(z, goal) of the paper, where z stands for the agent's whole state: (z_t, s_t) and, in the augmented
    MDP, the committed actions. Without them the value of the last H steps' choices would be invisible: an
    action chosen at the end of a rollout has not yet reached z when the rollout stops."""

    def __init__(self, state_dim: int, goal_dim: int, cfg: AgentConfig):
        super().__init__()
        self.net = mlp(state_dim + 2 * SUB_ACTIONS * len(CHANNELS) + goal_dim, 1, cfg.hidden)

    def forward(self, state: Tensor, committed: Tensor, goal: Tensor) -> Tensor:
        """-softplus(.) <= 0, as a discounted sum of the paper's rewards is: an unconstrained critic drifted
        positive in states no data visited, and the actor, whose objective ends in V, steered there."""
        return -F.softplus(self.net(torch.cat([state, committed.flatten(1), goal], -1)).squeeze(-1))


def imagine(
    model: VLD,
    policy: Policy,
    z: Tensor,
    s: Tensor,
    committed: Tensor,
    goal: Tensor,
    horizon: int,
    action_delay: int,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Roll the policy out in the model for `horizon` steps from (z, s) with committed (a_{t-1}, a_t).
    Returns rewards (H, B), the final state (z, s and the committed actions) and the mean KL of the policy's
    pre-squash Gaussians from N(0, 1) over the rollout."""
    rewards, kl = [], 0.0
    flt: Filter = model.filter
    for _ in range(horizon):
        feat = model.readout(z)
        mean, std = policy.distribution(torch.cat([z, s], -1), committed, model.goal_inputs(z, goal, feat))
        a_next = policy.squash(mean + std * torch.randn_like(mean))
        kl = kl + kl_normal(mean, std**2, torch.zeros_like(mean), torch.ones_like(std)).mean() / horizon
        rewards.append(model.reward_mean(z, committed[:, 1].flatten(1), goal, feat))
        u = committed[:, 1 - action_delay].flatten(1)  # the control that drives z_t -> z_{t+1}
        z, s = flt.prior_step(z, s, u)
        committed = torch.stack([committed[:, 1], a_next], 1)
    return torch.stack(rewards), z, s, committed, kl


def discounted(rewards: Tensor, final_value: Tensor, gamma: float) -> Tensor:
    """sum_i gamma^i r_i + gamma^H V: rewards (H, B), final_value (B,)."""
    h = rewards.shape[0]
    powers = gamma ** torch.arange(h, dtype=rewards.dtype, device=rewards.device)
    return (powers[:, None] * rewards).sum(0) + gamma**h * final_value


def agent_losses(
    model: VLD,
    policy: Policy,
    value: Value,
    target: Value,
    start: dict[str, Tensor],
    cfg: AgentConfig,
    action_delay: int,
) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
    """(actor loss, critic loss, metrics) from one imagined batch. start: detached z, s (B, .), committed
    (B, 2, 8, 4) and goal (B, G). The actor loss depends on the model and the critic; the caller must take its
    gradient with respect to the policy's parameters only."""
    goal = start["goal"]
    rewards, z_end, s_end, committed_end, policy_kl = imagine(
        model, policy, start["z"], start["s"], start["committed"], goal, cfg.horizon, action_delay
    )
    end = torch.cat([z_end, s_end], -1)
    goal_end = model.goal_inputs(z_end, goal)
    ret = discounted(rewards, value(end, committed_end, goal_end), cfg.gamma)
    actor_loss = -ret.mean() + cfg.prior_weight * policy_kl
    with torch.no_grad():
        y = discounted(rewards, target(end, committed_end, goal_end), cfg.gamma)
    v = value(torch.cat([start["z"], start["s"]], -1), start["committed"], model.goal_inputs(start["z"], goal))
    critic_loss = 0.5 * ((v - y) ** 2).mean()
    metrics = {"imagined_return": ret.detach().mean(), "imagined_reward": rewards.detach().mean(),
               "policy_kl": policy_kl.detach()}  # fmt: skip
    return actor_loss, critic_loss, metrics


def actor_gradients(actor_loss: Tensor, policy: Policy) -> None:
    """Set .grad of the policy's parameters, and of nothing else, from the actor loss."""
    params = list(policy.parameters())
    for p, g in zip(params, torch.autograd.grad(actor_loss, params), strict=True):
        p.grad = g


@torch.no_grad()
def polyak(target: nn.Module, source: nn.Module, rate: float) -> None:
    """phi' <- rate phi + (1 - rate) phi'."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.lerp_(s, rate)
