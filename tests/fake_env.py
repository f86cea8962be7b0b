"""A deterministic pixel env for wrapper and vector-env tests: frame k is filled with the value k."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class CountingEnv(gym.Env):
    """RGB 210x160 frames whose pixels all equal the frame counter (mod 256); reward = counter.

    The episode terminates after `episode_frames` raw frames (or a length drawn from that range at
    each reset). Reset returns frame 0.
    `lives` and `ale` are absent on purpose: wrappers must not need them.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, episode_frames: int | tuple[int, int] = 1000, shape=(210, 160, 3)):
        self.observation_space = gym.spaces.Box(0, 255, shape, np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self.episode_frames = episode_frames
        self.shape = shape
        self.t = 0
        self.actions: list[int] = []
        self.resets = 0

    def _frame(self):
        return np.full(self.shape, self.t % 256, np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.resets += 1
        # A (low, high) range draws each episode's length, so envs of one batch end at different steps.
        lo_hi = self.episode_frames
        self.length = lo_hi if isinstance(lo_hi, int) else int(self.np_random.integers(lo_hi[0], lo_hi[1] + 1))
        return self._frame(), {}

    def step(self, action):
        self.actions.append(int(action))
        self.t += 1
        return self._frame(), float(self.t), self.t >= self.length, False, {}


class BrokenEnv(CountingEnv):
    def step(self, action):
        raise ValueError("boom")
