"""curiosity/algo/reward.py, analytically: the forward filter, running moments, the reward
normaliser, mixing, and intrinsic rewards computed in chunks equal to one pass."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from curiosity.algo import reward
from curiosity.algo.reward import RewardForwardFilter, RewardNormalizer, RunningMeanStd, intrinsic_reward, mix_rewards
from tests.algo.rollouts import E, T, make_agent, real_rollout


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def test_forward_filter_accumulates_forward_in_time_and_never_resets():
    f = RewardForwardFilter(gamma=0.5)
    assert f.update(t([1.0, 10.0])).tolist() == [1.0, 10.0]  # first call: rewems = r
    assert f.update(t([2.0, 0.0])).tolist() == [2.5, 5.0]
    assert f.update(t([3.0, 0.0])).tolist() == [4.25, 2.5]


def test_running_mean_std_matches_pooled_moments():
    rms = RunningMeanStd()
    rng = np.random.default_rng(0)
    a, b = rng.normal(2.0, 3.0, 1000), rng.normal(-1.0, 0.5, 3000)
    for x in (a, b):
        rms.update_from_moments(x.mean(), x.var(), len(x))
    pooled = np.concatenate([a, b])
    # The prior (mean 0, var 1, count 1e-4) weighs 1e-4 / 4000 against the data.
    assert rms.mean == pytest.approx(pooled.mean(), rel=1e-6)
    assert rms.var == pytest.approx(pooled.var(), rel=1e-6)
    assert rms.count == pytest.approx(4000 + 1e-4)


def test_running_mean_std_first_update_by_hand():
    rms = RunningMeanStd()
    rms.update_from_moments(2.0, 4.0, 1.0)
    total = 1.0 + 1e-4
    assert rms.mean == pytest.approx(2.0 * 1.0 / total)
    assert rms.var == pytest.approx((1.0 * 1e-4 + 4.0 * 1.0 + 4.0 * 1e-4 * 1.0 / total) / total)


def test_reward_normalizer_divides_by_std_of_filtered_rewards():
    norm = RewardNormalizer(gamma=0.5)
    rewards = t([[1.0, 2.0, 3.0], [0.0, 0.0, 4.0]])
    out = norm(rewards)
    filtered = np.array([[1.0, 2.5, 4.25], [0.0, 0.0, 4.0]])
    rms = RunningMeanStd()
    rms.update_from_moments(filtered.mean(), filtered.var(), filtered.size)
    np.testing.assert_allclose(out.numpy(), rewards.numpy() / np.sqrt(rms.var), rtol=1e-6)
    assert (out >= 0).all()  # no mean subtraction: curiosity rewards stay non-negative


def test_mix_rewards_clips_only_the_game_reward():
    out = mix_rewards(t([[5.0, -3.0, 0.5]]), t([[2.0, 2.0, 2.0]]), ext_coeff=1.0, int_coeff=0.01)
    np.testing.assert_allclose(out.numpy(), [[1.02, -0.98, 0.52]], rtol=1e-6)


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
