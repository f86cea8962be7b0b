"""From a rollout to the reward PPO optimises (docs/authors-code.md §2.2, §2.3).

After the rollout, with the pre-update networks: the intrinsic reward is the forward-dynamics error
in feature space; it is mixed with the clipped game reward and divided by the running std of a
discounted sum of past rewards.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from curiosity.algo.agent import Agent
from curiosity.algo.rollout import Rollout
from curiosity.algo.world import SOLO, World

SAMPLES_PER_CHUNK = 2048  # 16 envs x 128 steps: the reference's 8 chunks of its 128 envs


@dataclass
class IntrinsicReward:
    rewards: torch.Tensor  # (E, T) unnormalised dynamics error
    feature_variance: float  # variance of phi over the rollout, averaged over feature dims
    features: tuple[torch.Tensor, torch.Tensor] | None  # (phi_t, phi_{t+1}), each (E, T, ...), when reusable


@torch.no_grad()
def intrinsic_reward(agent: Agent, rollout: Rollout, world: World = SOLO) -> IntrinsicReward:
    e, t = rollout.num_envs, rollout.num_steps
    chunk = max(1, SAMPLES_PER_CHUNK // t)
    keep = agent.features.reuse_features
    rewards, kept = [], []
    total: torch.Tensor | None = None
    total_sq: torch.Tensor | None = None
    for seg in rollout.minibatches(chunk):
        m = seg.num_envs
        with agent.autocast():
            enc, enc_next = agent.encode(agent.normalise(seg.stacks), m, t)
            rewards.append(agent.dynamics_error(enc.features, enc_next.features, seg.actions).view(m, t))
        phi = enc.features.flatten(1).double()
        total = phi.sum(0) if total is None else total + phi.sum(0)
        total_sq = (phi * phi).sum(0) if total_sq is None else total_sq + (phi * phi).sum(0)
        if keep:
            kept.append((enc.features.view(m, t, -1), enc_next.features.view(m, t, -1)))
    assert total is not None and total_sq is not None  # e >= 1: at least one chunk
    n = e * t * world.size
    total, total_sq = world.sum(total), world.sum(total_sq)
    variance = (total_sq / n - (total / n) ** 2).mean().item()
    features = None
    if keep:
        features = (torch.cat([k[0] for k in kept]), torch.cat([k[1] for k in kept]))
    return IntrinsicReward(torch.cat(rewards), variance, features)


def mix_rewards(ext: torch.Tensor, intrinsic: torch.Tensor, ext_coeff: float, int_coeff: float) -> torch.Tensor:
    """ext_coeff * clip(r_ext, -1, 1) + int_coeff * r_int: the game reward is clipped only here."""
    return ext_coeff * ext.clamp(-1.0, 1.0) + int_coeff * intrinsic


class RunningMeanStd:
    """baselines' RunningMeanStd: starts at mean 0, var 1, count 1e-4; merges batches by Chan's formula."""

    def __init__(self):
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def update_from_moments(self, batch_mean: float, batch_var: float, batch_count: float) -> None:
        delta = batch_mean - self.mean
        total = self.count + batch_count
        m2 = self.var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total
        self.mean = self.mean + delta * batch_count / total
        self.var = m2 / total
        self.count = total

    def state_dict(self) -> dict:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]


class RewardForwardFilter:
    """rewems <- rewems * gamma + r, per env, fed in forward time order and never reset.

    This is a discounted sum of *past* rewards ('for convenience we do the discounting backwards in
    time', maintainers in large-scale-curiosity#6), carried across episodes and rollouts.
    """

    def __init__(self, gamma: float):
        self.gamma = gamma
        self.rewems: torch.Tensor | None = None

    def update(self, rews: torch.Tensor) -> torch.Tensor:
        self.rewems = rews.clone() if self.rewems is None else self.rewems * self.gamma + rews
        return self.rewems


class RewardNormalizer:
    """Divide rewards by the running std of the forward-filtered reward: no mean subtraction, no epsilon, no clip."""

    def __init__(self, gamma: float):
        self.filter = RewardForwardFilter(gamma)
        self.rms = RunningMeanStd()

    def __call__(self, rewards: torch.Tensor, world: World = SOLO) -> torch.Tensor:
        """Each rank filters its own envs; the moments are over every rank's (the reference's mpi_moments)."""
        filtered = torch.stack([self.filter.update(rewards[:, t]) for t in range(rewards.shape[1])], dim=1).double()
        count = filtered.numel() * world.size
        self.rms.update_from_moments(world.mean(filtered).item(), world.var(filtered).item(), count)
        return rewards / self.rms.var**0.5

    def state_dict(self) -> dict:
        rewems = None if self.filter.rewems is None else self.filter.rewems.cpu()
        return {"rms": self.rms.state_dict(), "rewems": rewems}

    def load_state_dict(self, state: dict, device: torch.device) -> None:
        self.rms.load_state_dict(state["rms"])
        self.filter.rewems = None if state["rewems"] is None else state["rewems"].to(device)
