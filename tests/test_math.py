"""Analytic tests of the RL math: GAE, the reward forward filter and running std, normalisations, PPO losses."""

import numpy as np
import pytest
import torch

from curiosity.algo.actions import ActionHeads
from curiosity.algo.networks import ObsNormalizer
from curiosity.algo.ppo import explained_variance, gae, normalize_advantages, ppo_losses
from curiosity.algo.reward import RewardForwardFilter, RewardNormalizer, RunningMeanStd, mix_rewards
from curiosity.envs import VecEnv, obs_stats
from curiosity.envs.wrappers import FrameStack, ProcessFrame84
from tests.fake_env import CountingEnv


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


def test_obs_normalizer_per_pixel_mean_scalar_std():
    norm = ObsNormalizer((2, 1, 1))
    norm.set_stats(np.array([[[10.0]], [[20.0]]], np.float32), 5.0)
    x = torch.tensor([[[[20]], [[20]]]], dtype=torch.uint8)
    assert norm(x).flatten().tolist() == [2.0, 0.0]


def test_random_agent_obs_stats_is_mean_and_mean_of_per_pixel_std():
    def make():
        return FrameStack(ProcessFrame84(CountingEnv(episode_frames=7)))

    with VecEnv(make, [0], 0) as one:
        mean, std = obs_stats(one, steps=20, seed=0)
    # Replay the same protocol: reset obs + 20 steps, reset on episode end.
    env = make()
    obs = [env.reset(seed=0)[0]]
    for _ in range(20):
        o, _, term, trunc, _ = env.step(0)
        obs.append(env.reset()[0] if term or trunc else o)
    obs = np.stack(obs).astype(np.float64)
    np.testing.assert_allclose(mean, obs.mean(0), rtol=1e-5)
    assert std == pytest.approx(obs.std(0).mean(), rel=1e-6)
    assert mean.shape == (4, 84, 84)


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
