"""curiosity/algo/ppo.py, analytically: GAE, advantage normalisation, explained variance, PPO's
losses, and the update on a real rollout, which trains exactly the trainable networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from curiosity import schema
from curiosity.algo.actions import ActionHeads
from curiosity.algo.ppo import (
    explained_variance,
    gae,
    learn,
    normalize_advantages,
    ppo_losses,
    ppo_update,
)
from curiosity.algo.reward import RewardNormalizer
from curiosity.config import AgentConfig
from tests.algo import agents
from tests.algo.rollouts import E, T, make_agent, real_rollout


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def brute_force_gae(r, v, v_last, dones, gamma, lam, use_dones):
    """A_t = sum_l (gamma*lam)^l delta_{t+l}, with the trace cut after a done when use_dones."""
    T = len(r)
    v_next = list(v[1:]) + [v_last]
    mask = [0.0 if (use_dones and d) else 1.0 for d in dones]
    delta = [r[i] + gamma * v_next[i] * mask[i] - v[i] for i in range(T)]
    adv = []
    for i in range(T):
        total, coef = 0.0, 1.0
        for j in range(i, T):
            total += coef * delta[j]
            if mask[j] == 0.0:
                break
            coef *= gamma * lam
        adv.append(total)
    return adv


def test_gae_constant_reward_zero_values_is_discounted_sum():
    adv, ret = gae(
        t([[1.0, 1.0, 1.0]]), t([[0.0, 0.0, 0.0]]), t([0.0]), torch.zeros(1, 3, dtype=torch.bool), 0.5, 1.0, False
    )
    assert adv.tolist() == [[1.75, 1.5, 1.0]]
    assert ret.tolist() == [[1.75, 1.5, 1.0]]


def test_gae_lambda_by_hand():
    # delta = 1 everywhere; A2 = 1, A1 = 1 + .25*1, A0 = 1 + .25*1.25
    adv, _ = gae(
        t([[1.0, 1.0, 1.0]]), t([[0.0, 0.0, 0.0]]), t([0.0]), torch.zeros(1, 3, dtype=torch.bool), 0.5, 0.5, False
    )
    assert adv.tolist() == [[1.3125, 1.25, 1.0]]


def test_gae_ignores_dones_by_default_and_bootstraps_through_resets():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(2, 6)), rng.normal(size=(2, 6))
    v_last = rng.normal(size=2)
    dones = np.zeros((2, 6), bool)
    dones[0, 2] = dones[1, 5] = True
    args = (t(r), t(v), t(v_last))
    adv_no, ret_no = gae(*args, torch.tensor(dones), 0.99, 0.95, use_dones=False)
    adv_zero, _ = gae(*args, torch.zeros(2, 6, dtype=torch.bool), 0.99, 0.95, use_dones=False)
    assert torch.equal(adv_no, adv_zero)  # dones change nothing: death is not the end
    for e in range(2):
        expected = brute_force_gae(r[e], v[e], v_last[e], dones[e], 0.99, 0.95, False)
        np.testing.assert_allclose(adv_no[e].numpy(), expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret_no.numpy(), adv_no.numpy() + v, rtol=1e-6, atol=1e-6)


def test_gae_with_dones_cuts_bootstrap_and_trace():
    rng = np.random.default_rng(1)
    r, v = rng.normal(size=(1, 5)), rng.normal(size=(1, 5))
    dones = np.array([[False, True, False, False, True]])
    adv, _ = gae(t(r), t(v), t([3.0]), torch.tensor(dones), 0.9, 0.8, use_dones=True)
    expected = brute_force_gae(r[0], v[0], 3.0, dones[0], 0.9, 0.8, True)
    np.testing.assert_allclose(adv[0].numpy(), expected, rtol=1e-5, atol=1e-6)
    assert adv[0, 4].item() == pytest.approx(r[0, 4] - v[0, 4], abs=1e-6)  # no bootstrap from the last value


def test_advantage_normalization_population_std():
    a = t([[1.0, 2.0], [3.0, 6.0]])
    out = normalize_advantages(a)
    mean, std = 3.0, np.sqrt(((np.array([1, 2, 3, 6]) - 3.0) ** 2).mean())
    np.testing.assert_allclose(out.numpy(), (a.numpy() - mean) / (std + 1e-7), rtol=1e-6)


def test_explained_variance():
    assert explained_variance(t([1.0, 2.0, 3.0]), t([1.0, 2.0, 3.0])) == pytest.approx(1.0)
    assert explained_variance(t([2.0, 2.0, 2.0]), t([1.0, 2.0, 3.0])) == pytest.approx(0.0)


def test_ppo_losses_at_ratio_one():
    logits = torch.zeros(4, 2)
    actions = torch.tensor([0, 1, 0, 1])
    old = torch.full((4,), np.log(0.5), dtype=torch.float32)
    adv = t([1.0, -2.0, 3.0, 0.0])
    out = ppo_losses(ActionHeads(2), logits, t([0.0, 1.0, 2.0, 3.0]), actions, old, adv, t([1.0, 1.0, 1.0, 1.0]), 0.1)
    assert out["policy"].item() == pytest.approx(-adv.mean().item())
    assert out["entropy"].item() == pytest.approx(np.log(2))
    assert out["value"].item() == pytest.approx(0.5 * np.mean([1.0, 0.0, 1.0, 4.0]))
    assert out["clipfrac"].item() == 0.0
    assert out["approx_kl"].item() == pytest.approx(0.0)


def test_ppo_policy_loss_is_pessimistically_clipped():
    # Two actions with p(a=0) = 0.75 now and 0.5 before: ratio 1.5 for action 0.
    logits = torch.log(t([[0.75, 0.25], [0.75, 0.25]]))
    old = torch.full((2,), np.log(0.5), dtype=torch.float32)
    adv = t([1.0, -1.0])
    out = ppo_losses(ActionHeads(2), logits, t([0.0, 0.0]), torch.tensor([0, 0]), old, adv, t([0.0, 0.0]), 0.1)
    # A>0: max(-1.5, -1.1) = -1.1 (clipped); A<0: max(1.5, 1.1) = 1.5 (unclipped)
    assert out["policy"].item() == pytest.approx((-1.1 + 1.5) / 2, rel=1e-5)
    assert out["clipfrac"].item() == 1.0
    assert out["approx_kl"].item() == pytest.approx(0.5 * np.log(1.5) ** 2, rel=1e-5)


def test_advantages_after_a_real_rollout_are_the_discounted_clipped_game_reward():
    # As Stable-Baselines3's GAE test: a value head fixed at zero makes the advantages analytic.
    # CountingEnv pays the frame counter (>= 1), clipped to 1; episodes of 2-9 frames end inside the
    # rollout, and with use_dones=False (death is not the end) the trace runs through every reset.
    agent = make_agent("idf")
    torch.nn.init.zeros_(agent.policy.value.weight)
    torch.nn.init.zeros_(agent.policy.value.bias)
    rollout = real_rollout(agent)
    assert rollout.dones.any() and (rollout.ext_rewards > 1).any()
    assert torch.equal(rollout.values, torch.zeros(E, T)) and torch.equal(rollout.last_values, torch.zeros(E))
    cfg = AgentConfig(ext_coeff=1.0, int_coeff=0.0, norm_rew=False, norm_adv=True, gamma=0.99, gae_lambda=0.95)
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg.lr)
    metrics = learn(agent, optimizer, RewardNormalizer(cfg.gamma), rollout, cfg, np.random.default_rng(0))
    decay = cfg.gamma * cfg.gae_lambda
    expected = np.mean([(1 - decay ** (T - t)) / (1 - decay) for t in range(T)])  # every env alike
    assert metrics["ppo/adv_mean"] == pytest.approx(expected, rel=1e-5)
    assert metrics["ppo/return_mean"] == pytest.approx(expected, rel=1e-5)  # returns = A + V, V = 0
    assert metrics["ppo/explained_variance"] == pytest.approx(0.0, abs=1e-6)
    assert all(np.isfinite(metrics[k]) for k in ("loss/policy", "loss/value", "loss/aux", "loss/dynamics"))
    assert agent.policy.value.weight.abs().sum() > 0  # the update really ran and trained the value head


@pytest.mark.parametrize("kind", ["rf", "idf"])
def test_full_update_changes_exactly_the_trainable_networks(kind):
    agent = agents.make_agent(kind)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    optimizer = torch.optim.Adam([p for p in agent.parameters() if p.requires_grad], lr=1e-3)
    rollout = agents.fake_rollout()
    adv, ret = torch.randn(4, 5), torch.randn(4, 5)
    cached = None
    if kind == "rf":
        from curiosity.algo.reward import intrinsic_reward

        cached = intrinsic_reward(agent, rollout).features
    losses = ppo_update(
        agent,
        optimizer,
        rollout,
        adv,
        ret,
        cached,
        AgentConfig(num_minibatches=2, update_epochs=2),
        np.random.default_rng(0),
    )
    after = agent.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert any(k.startswith("policy.") for k in changed)
    assert any(k.startswith("dynamics.") for k in changed)
    feature_changed = any(k.startswith("features.") for k in changed)
    assert feature_changed == (kind == "idf")
    assert not any(k.startswith("obs_norm.") for k in changed)
    assert set(losses) >= {"policy", "value", "entropy", "aux", "dynamics", "total", "approx_kl", "clipfrac"}
    if kind == "rf":
        assert losses["aux"] == 0.0


def test_learn_returns_exactly_the_metrics_the_schema_lists_and_must_be_finite_is_among_them():
    from curiosity.algo.ppo import learn
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.config import AgentConfig
    from tests.algo.rollouts import make_agent, real_rollout

    agent, cfg = make_agent("idf"), AgentConfig(update_epochs=1)
    metrics = learn(agent, torch.optim.Adam(agent.parameters()), RewardNormalizer(cfg.gamma), real_rollout(agent),
                    cfg, np.random.default_rng(0))  # fmt: skip
    assert sorted(metrics) == sorted(schema.LEARN_METRICS)
    assert set(schema.MUST_BE_FINITE) < set(schema.LEARN_METRICS)
