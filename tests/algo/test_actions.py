"""curiosity/algo/actions.py: one categorical per head, against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from curiosity.algo.actions import ActionHeads


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def test_multi_head_log_prob_entropy_and_one_hot_against_a_hand_computation():
    # Two heads of sizes 2 and 3; joint action a = 3 * d1 + d2 (first head most significant).
    heads = ActionHeads((2, 3))
    p1, p2 = np.array([0.25, 0.75]), np.array([0.5, 0.3, 0.2])
    logits = torch.log(t([[*p1, *p2]]).repeat(6, 1)) + t([[1.0, 1.0, -2.0, -2.0, -2.0]])  # shifts cancel per head
    actions = torch.arange(6)
    logp, entropy = heads.log_prob_and_entropy(logits, actions)
    expected = [np.log(p1[a // 3] * p2[a % 3]) for a in range(6)]
    np.testing.assert_allclose(logp.numpy(), expected, rtol=1e-6)
    h = -(p1 * np.log(p1)).sum() - (p2 * np.log(p2)).sum()
    np.testing.assert_allclose(entropy.numpy(), [h] * 6, rtol=1e-6)
    assert heads.n == 6 and heads.width == 5
    assert heads.one_hot(torch.tensor([5]), torch.float32).tolist() == [[0, 1, 0, 0, 1]]
    # The IDF loss: minus the log-likelihood, summed over heads.
    np.testing.assert_allclose(heads.cross_entropy(logits, actions).numpy(), -np.array(expected), rtol=1e-6)


def test_multi_head_sampling_is_each_heads_own_distribution():
    torch.manual_seed(0)
    heads = ActionHeads((2, 3))
    logits = torch.log(t([[0.25, 0.75, 0.5, 0.3, 0.2]])).repeat(60_000, 1)
    a = heads.sample(logits)
    first, second = (a // 3).float(), a % 3
    assert first.mean().item() == pytest.approx(0.75, abs=0.01)
    np.testing.assert_allclose(torch.bincount(second, minlength=3).numpy() / len(a), [0.5, 0.3, 0.2], atol=0.01)
    assert a.min() >= 0 and a.max() < heads.n


def test_one_head_is_the_single_categorical_to_the_bit():
    torch.manual_seed(3)
    logits, actions = torch.randn(64, 7), torch.randint(0, 7, (64,))
    heads = ActionHeads(7)
    logp, entropy = heads.log_prob_and_entropy(logits, actions)
    logp_all = torch.log_softmax(logits, dim=-1)
    assert torch.equal(logp, logp_all.gather(1, actions[:, None]).squeeze(1))
    assert torch.equal(entropy, -(logp_all.exp() * logp_all).sum(-1))
    assert torch.equal(heads.one_hot(actions, torch.float32), torch.nn.functional.one_hot(actions, 7).float())
    torch.manual_seed(4)
    sampled = heads.sample(logits)
    torch.manual_seed(4)
    assert torch.equal(sampled, torch.argmax(logits - torch.log(-torch.log(torch.rand_like(logits))), dim=-1))
