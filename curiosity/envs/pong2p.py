"""Two-player Pong with one curious agent on both paddles (docs/authors-code.md §5.3, `make_multi_pong`).

PettingZoo's pong_v3 on multi-agent-ale-py, with the ROM ale-py ships. The agent picks one of the
36 joint actions (6 per paddle, mixed radix: a = first * 6 + second); the game reward is dropped
(the reference's NoReward), so the useful metric is the episode length, i.e. how long rallies last.
Then: repeat 4 frames, keep the last -> 84x84 grayscale, no crop -> stack of 4.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from curiosity.config import EnvConfig
from curiosity.envs.checks import at_least, importable
from curiosity.envs.wrappers import ExtraTimeLimit, FrameSkip, FrameStack, ProcessFrame84


@dataclass
class Pong2PConfig(EnvConfig):
    """Two-player Pong: one agent plays both paddles through the joint action (docs/authors-code.md §5.3)."""

    kind: str = "pong2p"
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (an episode is a whole game)


PER_PLAYER = 6  # pong_v3's minimal action set: NOOP, FIRE, RIGHT, LEFT, RIGHTFIRE, LEFTFIRE


def validate(cfg: Pong2PConfig) -> None:
    at_least(cfg, max_episode_steps=0)
    importable("pettingzoo.atari.pong_v3", "pettingzoo[atari]", cfg)


def label(cfg: Pong2PConfig) -> str:
    return "Pong2P"


def joint_to_players(action: int) -> tuple[int, int]:
    return divmod(int(action), PER_PLAYER)


class JointPong(gym.Env):
    """The two-agent parallel env as a single-agent Gymnasium env: joint actions in, no reward out."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, render_mode: str | None = None):
        import ale_py
        from pettingzoo.atari import pong_v3

        roms = os.path.dirname(str(ale_py.roms.get_rom_path("pong")))  # AutoROM cannot download here
        self._env = pong_v3.parallel_env(auto_rom_install_path=roms, render_mode=render_mode)
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0, 255, (210, 160, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(PER_PLAYER * PER_PLAYER)

    def reset(self, *, seed=None, options=None):
        obs, _ = self._env.reset(seed=seed)
        return obs["first_0"], {}

    def step(self, action):
        first, second = joint_to_players(action)
        obs, _, terminated, truncated, _ = self._env.step({"first_0": first, "second_0": second})
        done = any(terminated.values()) or any(truncated.values())
        return obs["first_0"], 0.0, done, False, {}

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()


def make_env(cfg: Pong2PConfig, render_mode: str | None = None) -> gym.Env:
    env: gym.Env = JointPong(render_mode)
    env = FrameSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    env = FrameStack(env)
    return ExtraTimeLimit(env, cfg.max_episode_steps) if cfg.max_episode_steps else env
