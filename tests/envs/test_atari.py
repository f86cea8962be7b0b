"""curiosity/envs/atari.py: the reference's Atari semantics: no-op resets, the episode cap, unclipped returns."""

from __future__ import annotations

import numpy as np
import pytest

from curiosity.config import ConfigError
from curiosity.envs import env_fn, make_vec_env, validate_env
from curiosity.envs.atari import AtariConfig, NoopReset, games
from tests.fake_env import CountingEnv


def test_noop_reset_plays_between_one_and_noop_max_noops():
    counts = set()
    for seed in range(40):
        env = NoopReset(CountingEnv(), noop_max=30)
        env.reset(seed=seed)
        counts.add(len(env.unwrapped.actions))
        assert set(env.unwrapped.actions) <= {0}
    assert min(counts) >= 1 and max(counts) <= 30 and len(counts) > 5


def test_atari_env_observation_and_action_space():
    env = env_fn(AtariConfig(game="Breakout"))()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert env.action_space.n == 4  # minimal action set
    assert env.unwrapped._frameskip == 1  # the wrappers skip frames, not ALE
    assert env.unwrapped.ale.getFloat("repeat_action_probability") == 0.0  # no sticky actions


def test_atari_episode_cap_and_montezuma_rooms():
    cfg = AtariConfig(game="MontezumaRevenge", max_episode_steps=30)
    with make_vec_env(cfg, seeds=[0, 1], num_workers=0) as venv:
        venv.reset()
        episodes = []
        for _ in range(31):
            *_, finished = venv.step(np.zeros(2, np.int64))
            episodes += finished
    assert len(episodes) == 2
    assert all(ep["length"] == 31 for ep in episodes)  # truncated after max_episode_steps + 1
    assert all(ep["visited_rooms"] == [1] for ep in episodes)  # standing still in the first room


def test_atari_returns_are_unclipped():
    # Space Invaders pays 5 to 30 points an alien: step rewards above 1 reach the agent as they are
    # (clipping happens only in the training reward), and each episode's return is their raw sum.
    cfg = AtariConfig(game="SpaceInvaders", max_episode_steps=200)
    with make_vec_env(cfg, seeds=list(range(4)), num_workers=0) as venv:
        venv.reset()
        rng = np.random.default_rng(0)
        running = np.zeros(4)
        checked, largest = 0, 0.0
        for _ in range(402):
            _, rewards, dones, finished = venv.step(rng.integers(0, venv.num_actions, 4))
            running += rewards
            largest = max(largest, float(rewards.max()))
            for ep in finished:
                assert ep["return"] == running[ep["env"]]
                checked += 1
            running[dones] = 0
    assert checked >= 4 and largest > 1


def test_every_game_name_is_validated():
    assert {"Breakout", "MontezumaRevenge", "Pong", "Seaquest"} <= set(games())
    validate_env(AtariConfig(game="Pong"))
    with pytest.raises(ConfigError, match="Did you mean Breakout") as err:
        validate_env(AtariConfig(game="Breakot"))
    assert "Valid games:" in str(err.value) and "MontezumaRevenge" in str(err.value)
