"""The algorithm's update: reward -> mixing -> normalisation -> GAE -> PPO epochs (docs/authors-code.md §2.3-§2.6).

`learn` is the whole step after a rollout; the trainer and the benchmark both call it.
"""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np
import torch

from curiosity.algo.actions import ActionHeads
from curiosity.algo.agent import Agent
from curiosity.algo.features.base import Encoding
from curiosity.algo.reward import RewardNormalizer, intrinsic_reward, mix_rewards
from curiosity.algo.rollout import Rollout, Segments
from curiosity.algo.world import SOLO, World
from curiosity.config import AgentConfig
from curiosity.schema import (
    FEAT_VARIANCE,
    INT_NORM_STD,
    INT_REWARD_MEAN,
    INT_REWARD_STD,
    LOSS_AUX,
    LOSS_DYNAMICS,
    LOSS_ENTROPY,
    LOSS_POLICY,
    LOSS_TOTAL,
    LOSS_VALUE,
    PERF_REWARD_S,
    PERF_UPDATE_S,
    PPO_ADV_MEAN,
    PPO_APPROX_KL,
    PPO_CLIPFRAC,
    PPO_EXPLAINED_VARIANCE,
    PPO_RETURN_MEAN,
)


def learn(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    reward_norm: RewardNormalizer,
    rollout: Rollout,
    cfg: AgentConfig,
    rng: np.random.Generator,
    world: World = SOLO,
) -> dict[str, float]:
    """Reward (with the pre-update networks), advantages, then the PPO epochs; returns this update's metrics
    (curiosity/schema.py: LEARN_METRICS), each over every rank's envs."""
    start = time.perf_counter()
    intrinsic = intrinsic_reward(agent, rollout, world)
    rewards = mix_rewards(rollout.ext_rewards, intrinsic.rewards, cfg.ext_coeff, cfg.int_coeff)
    if cfg.norm_rew:
        rewards = reward_norm(rewards, world)
    advantages, returns = gae(
        rewards, rollout.values, rollout.last_values, rollout.dones, cfg.gamma, cfg.gae_lambda, cfg.use_dones
    )
    adv_mean = world.mean(advantages).item()
    if cfg.norm_adv:
        advantages = normalize_advantages(advantages, world)
    reward_s = time.perf_counter() - start

    losses = ppo_update(agent, optimizer, rollout, advantages, returns, intrinsic.features, cfg, rng, world)
    return {
        INT_REWARD_MEAN: world.mean(intrinsic.rewards).item(),
        INT_REWARD_STD: world.std(intrinsic.rewards).item(),
        INT_NORM_STD: reward_norm.rms.var**0.5,
        FEAT_VARIANCE: intrinsic.feature_variance,
        LOSS_POLICY: losses["policy"],
        LOSS_VALUE: losses["value"],
        LOSS_ENTROPY: losses["entropy"],
        LOSS_AUX: losses["aux"],
        LOSS_DYNAMICS: losses["dynamics"],
        LOSS_TOTAL: losses["total"],
        PPO_APPROX_KL: losses["approx_kl"],
        PPO_CLIPFRAC: losses["clipfrac"],
        PPO_EXPLAINED_VARIANCE: explained_variance(rollout.values, returns, world),
        PPO_ADV_MEAN: adv_mean,
        PPO_RETURN_MEAN: world.mean(returns).item(),
        PERF_REWARD_S: reward_s,
        PERF_UPDATE_S: time.perf_counter() - start - reward_s,
    }


def make_optimizer(agent: Agent, lr: float) -> torch.optim.Adam:
    """One Adam over every trainable parameter, TF's defaults (betas (0.9, 0.999), eps 1e-8).

    Fused: one kernel updates every parameter, where the default runs a dozen elementwise passes
    per tensor (faster on CPU: docs/measurements.md). Same math to float
    rounding, given that each gradient has its parameter's memory layout: the fused kernel relies
    on it, and autograd guarantees it.
    """
    trainable = [p for p in agent.parameters() if p.requires_grad]
    return torch.optim.Adam(trainable, lr=lr, fused=True)


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    last_values: torch.Tensor,
    dones: torch.Tensor,
    gamma: float,
    gae_lambda: float,
    use_dones: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over (E, T) buffers; returns (advantages, returns = A + V).

    With use_dones=False (the paper's default) episode ends are ignored: the value bootstraps
    across the reset, so the agent never learns that dying ends its stream of reward.
    """
    advantages = torch.zeros_like(rewards)
    last_gae = torch.zeros_like(last_values)
    for t in reversed(range(rewards.shape[1])):
        next_values = last_values if t == rewards.shape[1] - 1 else values[:, t + 1]
        nonterminal = (1.0 - dones[:, t].float()) if use_dones else 1.0
        delta = rewards[:, t] + gamma * next_values * nonterminal - values[:, t]
        last_gae = delta + gamma * gae_lambda * nonterminal * last_gae
        advantages[:, t] = last_gae
    return advantages, advantages + values


def normalize_advantages(advantages: torch.Tensor, world: World = SOLO) -> torch.Tensor:
    """Once per update over the whole batch (every rank's), population std, epsilon 1e-7 (docs/authors-code.md §2.5)."""
    return (advantages - world.mean(advantages)) / (world.std(advantages) + 1e-7)


def explained_variance(pred: torch.Tensor, target: torch.Tensor, world: World = SOLO) -> float:
    var = world.var(target)
    return float("nan") if var == 0 else (1.0 - world.var(target - pred) / var).item()


def ppo_losses(
    heads: ActionHeads,
    logits: torch.Tensor,
    values: torch.Tensor,
    actions: torch.Tensor,
    old_logp: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    clip_coef: float,
) -> dict[str, torch.Tensor]:
    """Clipped policy loss, entropy and 0.5 * MSE value loss (no value clipping), plus diagnostics."""
    logp, entropy_per_sample = heads.log_prob_and_entropy(logits, actions)
    ratio = torch.exp(logp - old_logp)
    pg = torch.max(-advantages * ratio, -advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef)).mean()
    entropy = entropy_per_sample.mean()
    value = 0.5 * (values - returns).pow(2).mean()
    with torch.no_grad():
        approx_kl = 0.5 * (logp - old_logp).pow(2).mean()
        clipfrac = ((ratio - 1.0).abs() > clip_coef).float().mean()
    return {"policy": pg, "entropy": entropy, "value": value, "approx_kl": approx_kl, "clipfrac": clipfrac}


def ppo_update(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    rollout: Rollout,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    features: tuple[torch.Tensor, torch.Tensor] | None,
    cfg: AgentConfig,
    rng: np.random.Generator,
    world: World = SOLO,
) -> dict[str, float]:
    """`update_epochs` passes over `num_minibatches` minibatches of whole env segments, one Adam step each.

    On several ranks each shuffles and cuts its own envs (the reference's per-process np.random.shuffle),
    so a step's minibatch is the union of the ranks' equal-sized ones, and their gradients are averaged.
    Returns the mean of each loss term over every minibatch (the reference logs only the first,
    pre-update one).
    """
    sums: dict[str, float] = defaultdict(float)
    count = 0
    for _ in range(cfg.update_epochs):
        order = torch.as_tensor(rng.permutation(rollout.num_envs), device=rollout.actions.device)
        envs_per_batch = rollout.num_envs // cfg.num_minibatches
        for batch in rollout.minibatches(envs_per_batch, order, advantages, returns, features):
            losses = minibatch_losses(agent, batch, cfg)
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            world.average_gradients(optimizer.param_groups[0]["params"])
            optimizer.step()
            for key, value in losses.items():
                sums[key] += value.item()
            count += 1
    return world.average({key: value / count for key, value in sums.items()})


def minibatch_losses(agent: Agent, batch: Segments, cfg: AgentConfig) -> dict[str, torch.Tensor]:
    """One minibatch's PPO loss + mean feature loss + mean dynamics loss, all weight 1 (docs/authors-code.md §2.6).

    The features of x_t and x_{t+1} are recomputed unless the feature space is frozen (random
    features), in which case the reward pass's are reused.
    """
    assert batch.advantages is not None and batch.returns is not None
    n = batch.num_envs * batch.num_steps
    x = agent.normalise(batch.stacks)
    with agent.autocast():
        logits, values = agent.policy(x[:n])
        if batch.features is not None:
            enc, enc_next = Encoding(batch.features[0]), Encoding(batch.features[1])
        else:
            enc, enc_next = agent.encode(x, batch.num_envs, batch.num_steps)
        aux = agent.features.aux_loss(enc, enc_next, batch.actions, x[:n]).mean()
        dynamics = agent.dynamics_error(enc.features, enc_next.features, batch.actions).mean()
    losses = ppo_losses(agent.heads, logits.float(), values.float(), batch.actions, batch.logp, batch.advantages,
                        batch.returns, cfg.clip_coef)  # fmt: skip
    losses["aux"], losses["dynamics"] = aux.float(), dynamics
    losses["total"] = (
        losses["policy"] - cfg.ent_coef * losses["entropy"] + cfg.vf_coef * losses["value"]
        + losses["aux"] + losses["dynamics"]
    )  # fmt: skip
    return losses
