"""The update end to end on real rollouts: advantages after the reward pipeline, chunked vs one-pass
intrinsic rewards, and reused vs recomputed random features."""

import numpy as np
import pytest
import torch

from curiosity.algo import reward
from curiosity.algo.agent import Agent
from curiosity.algo.ppo import learn, minibatch_losses
from curiosity.algo.reward import RewardNormalizer, intrinsic_reward
from curiosity.algo.rollout import RolloutCollector
from curiosity.config import AgentConfig, FeatConfig
from curiosity.envs.vector import VecEnv
from tests.test_rollout import stacked_counting_env

E, T, NA = 8, 16, 3  # 8 envs: one per minibatch at the default num_minibatches


def real_rollout(agent, seed=0):
    with VecEnv(stacked_counting_env, seeds=list(range(seed, seed + E)), num_workers=0) as venv:
        torch.manual_seed(seed)
        return RolloutCollector(venv, T, torch.device("cpu")).collect(agent)


def make_agent(kind: str, **feat) -> Agent:
    torch.manual_seed(0)
    return Agent((4, 84, 84), NA, FeatConfig(kind=kind, **feat), np.full((4, 84, 84), 100.0, np.float32), 50.0)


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


@pytest.mark.parametrize("kind", ["rf", "idf", "vae", "pixels"])
def test_chunked_intrinsic_rewards_equal_one_pass(kind, monkeypatch):
    agent = make_agent(kind)
    rollout = real_rollout(agent)
    monkeypatch.setattr(reward, "SAMPLES_PER_CHUNK", E * T)  # every env in one pass
    whole = intrinsic_reward(agent, rollout)
    monkeypatch.setattr(reward, "SAMPLES_PER_CHUNK", 3 * T)  # chunks of 3, 3 and 2 envs
    chunked = intrinsic_reward(agent, rollout)
    torch.testing.assert_close(chunked.rewards, whole.rewards, rtol=1e-5, atol=1e-6)
    assert chunked.feature_variance == pytest.approx(whole.feature_variance, rel=1e-6)
    assert whole.rewards.shape == (E, T) and whole.rewards.std() > 0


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
