"""curiosity/algo/features/rf.py: random features are frozen, so the reward pass's are reused."""

from __future__ import annotations

import numpy as np
import torch

from curiosity.algo.ppo import minibatch_losses
from curiosity.algo.reward import intrinsic_reward
from curiosity.config import AgentConfig
from tests.algo.rollouts import E, T, make_agent, real_rollout


def test_random_features_are_frozen():
    agent = make_agent("rf")
    assert all(not p.requires_grad for p in agent.features.parameters())


def test_reused_random_features_equal_recomputed_ones():
    agent = make_agent("rf")
    rollout = real_rollout(agent)
    intrinsic = intrinsic_reward(agent, rollout)
    assert intrinsic.features is not None  # random features are frozen: the reward pass's are kept
    advantages, returns = torch.randn(E, T), torch.randn(E, T)
    order = torch.as_tensor(np.random.default_rng(0).permutation(E))
    cfg = AgentConfig()
    reused = rollout.minibatches(2, order, advantages, returns, intrinsic.features)
    recomputed = rollout.minibatches(2, order, advantages, returns, None)
    for a, b in zip(reused, recomputed, strict=True):
        assert b.features is None
        with torch.no_grad():
            la, lb = minibatch_losses(agent, a, cfg), minibatch_losses(agent, b, cfg)
        for key in ("dynamics", "total", "policy"):
            torch.testing.assert_close(la[key], lb[key], rtol=1e-5, atol=1e-6)
