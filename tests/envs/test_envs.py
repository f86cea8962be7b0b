"""curiosity/envs/__init__.py: the families behind one contract, and the random agent's observation statistics."""

from __future__ import annotations

import numpy as np
import pytest

from curiosity.envs import VecEnv, obs_stats
from curiosity.envs.wrappers import FrameStack, ProcessFrame84
from tests.fake_env import CountingEnv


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
