"""curiosity/envs/mario.py: Super Mario Bros with the reference's actions, frames, reward and levels
(docs/authors-code.md §5.2)."""

from __future__ import annotations

import numpy as np
import pytest

from curiosity.config import ConfigError
from curiosity.envs import env_fn, validate_env
from curiosity.envs.mario import ACTIONS, MarioConfig, XProgressReward
from curiosity.envs.wrappers import FrameSkip


def wrappers(env):
    chain = [env]
    while hasattr(chain[-1], "env"):
        chain.append(chain[-1].env)
    return chain


def test_mario_action_set_is_the_references_14_button_combinations():
    env = env_fn(MarioConfig())()
    assert env.action_space.n == 14
    joypad = next(w for w in wrappers(env) if hasattr(w, "masks"))
    # NES bits: right 128, left 64, down 32, up 16, B 2, A 1
    assert joypad.masks == [0, 16, 32, 64, 128, 2, 1, 3, 66, 65, 67, 130, 129, 131]
    assert [len(c) for c in ACTIONS] == [1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 3, 2, 2, 3]
    skip = next(w for w in wrappers(env) if isinstance(w, FrameSkip))
    assert skip._skip == 4  # the last frame is kept (FrameSkip, tested in test_envs)
    env.close()


def test_mario_observation_is_a_cropped_84x84_gray_stack_detached_from_the_emulator():
    env = env_fn(MarioConfig())()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    retro = next(w for w in wrappers(env) if type(w).__name__ == "RetroScreen")
    assert retro.observation_space.shape == (224, 240, 3)
    first = obs.copy()
    for _ in range(5):
        env.step(4)
    np.testing.assert_array_equal(obs, first)  # later frames did not write into an earlier observation
    env.close()


def test_mario_episode_lasts_until_game_over_and_rewards_x_progress():
    env = env_fn(MarioConfig())()
    _, info = env.reset(seed=0)
    start_x, lives, total, steps = info["x_pos"], [info["life"]], 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(4)  # RIGHT into the first goomba, three times
        steps += 1
        assert reward >= 0
        total += reward
        lives.append(info["life"])
        if terminated or truncated:
            break
    assert terminated and info["is_game_over"]
    assert {2, 1} <= set(lives[:-1])  # deaths with lives left did not end the episode
    assert 0 < total <= info["x_pos_max"] - start_x  # x-progress, never more than the furthest x reached
    assert info["episode_extra"] == {"levels": ["1-1"]}
    env.close()


def test_mario_starts_at_the_named_level():
    env = env_fn(MarioConfig(level="1-3"))()
    _, info = env.reset(seed=0)
    assert (info["world"], info["stage"]) == (1, 3)
    with pytest.raises(ConfigError, match="unknown Mario level env.level='9-1'"):
        validate_env(MarioConfig(level="9-1"))


class LevelScript:
    """Infos of a scripted run: x positions on level 1-1, then on 1-2."""

    def __init__(self, steps):
        self.steps, self.i = steps, 0
        self.observation_space = self.action_space = None

    def reset(self, **kwargs):
        self.i = 0
        world, stage, x = self.steps[0]
        return None, {"world": world, "stage": stage, "x_pos": x}

    def step(self, action):
        self.i += 1
        world, stage, x = self.steps[self.i]
        return None, 0.0, self.i == len(self.steps) - 1, False, {"world": world, "stage": stage, "x_pos": x}


def test_x_progress_reward_and_levels_by_hand():
    steps = [(1, 1, 40), (1, 1, 50), (1, 1, 45), (1, 1, 60), (1, 2, 30), (1, 2, 35), (1, 2, 20)]
    env = XProgressReward.__new__(XProgressReward)
    env.env = LevelScript(steps)
    env._level, env._max_x, env._levels = None, 0, set()
    env.reset()
    rewards, info = [], {}
    for _ in range(len(steps) - 1):
        _, reward, _, _, info = env.step(0)
        rewards.append(reward)
    # furthest x: 50 (+10), 45 (no), 60 (+10); level change -> 0 and restart at 30; 35 (+5); 20 (no)
    assert rewards == [10.0, 0.0, 10.0, 0.0, 5.0, 0.0]
    assert info["episode_extra"] == {"levels": ["1-1", "1-2"]}
