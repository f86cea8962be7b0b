"""curiosity/algo/agent.py: which loss trains which network (docs/authors-code.md §3.6)."""

from __future__ import annotations

import pytest
import torch

from curiosity.algo.agent import split_next
from tests.algo.agents import backward_of, grads, make_agent


def test_split_next_uses_following_step_then_last_obs():
    h = torch.arange(2 * 3 + 2).float()[:, None]  # env0: 0 1 2, env1: 3 4 5, last: 6 (env0) 7 (env1)
    cur, nxt = split_next(h, 2, 3)
    assert cur.flatten().tolist() == [0, 1, 2, 3, 4, 5]
    assert nxt.flatten().tolist() == [1, 2, 6, 4, 5, 7]


@pytest.mark.parametrize("kind", ["rf", "idf", "vae"])
def test_dynamics_loss_never_reaches_the_features(kind):
    agent = make_agent(kind)
    backward_of(agent, "dynamics")
    assert all(g is None for g in grads(agent.features))
    assert all(g is None for g in grads(agent.policy))
    assert all(g is not None and g.abs().sum() > 0 for g in grads(agent.dynamics))


@pytest.mark.parametrize("kind", ["idf", "vae"])
def test_feature_loss_trains_only_the_features(kind):
    agent = make_agent(kind)
    backward_of(agent, "aux")
    assert all(g is None for g in grads(agent.policy) + grads(agent.dynamics))
    assert any(g is not None and g.abs().sum() > 0 for g in grads(agent.features))


@pytest.mark.parametrize("kind", ["idf", "vae"])
def test_policy_loss_does_not_train_features_or_dynamics(kind):
    agent = make_agent(kind)
    backward_of(agent, "policy")
    assert all(g is None for g in grads(agent.features) + grads(agent.dynamics))
