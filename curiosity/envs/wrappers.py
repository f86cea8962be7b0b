"""Preprocessing wrappers shared by the pixel environments, written to match the authors' code.

The reference (openai/large-scale-curiosity `wrappers.py` and baselines `atari_wrappers.py`) is
reproduced exactly rather than through Gymnasium's AtariPreprocessing, which resizes with OpenCV's
INTER_AREA, converts to grayscale differently and max-pools differently (docs/authors-code.md §5.7).
"""

from __future__ import annotations

import itertools
from collections import deque

import gymnasium as gym
import numpy as np
from PIL import Image

FRAME_SIZE = 84
FRAME_STACK = 4


class MaxAndSkip(gym.Wrapper):
    """Repeat the action `skip` raw frames, sum the rewards, return the max of the last two frames seen.

    The two-frame buffer persists across agent steps (the repo's version, not baselines'): when the
    episode ends on the first sub-step, the max also covers the previous step's last frame.
    """

    def __init__(self, env: gym.Env, skip: int = 4):
        super().__init__(env)
        self._skip = skip
        self._frames: deque[np.ndarray] = deque(maxlen=2)

    def reset(self, **kwargs):
        self._frames.clear()
        obs, info = self.env.reset(**kwargs)
        self._frames.append(obs)
        return obs, info

    def step(self, action):
        total_reward = 0.0
        merged_info: dict = {}
        terminated = truncated = False
        for _ in range(self._skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            merged_info.update(info)
            self._frames.append(obs)
            total_reward += float(reward)
            if terminated or truncated:
                break
        return np.max(np.stack(self._frames), axis=0), total_reward, terminated, truncated, merged_info


class FrameSkip(gym.Wrapper):
    """Repeat the action `skip` frames and keep the last frame (the reference's Mario and Pong wrapper)."""

    def __init__(self, env: gym.Env, skip: int = 4):
        super().__init__(env)
        self._skip = skip

    def step(self, action):
        total_reward = 0.0
        merged_info: dict = {}
        for _ in range(self._skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            merged_info.update(info)
            total_reward += float(reward)
            if terminated or truncated:
                break
        return obs, total_reward, terminated, truncated, merged_info


def process_frame84(frame: np.ndarray, crop: bool = False) -> np.ndarray:
    """RGB frame -> 84x84 uint8 grayscale: float luma, Pillow bilinear resize, truncating cast.

    Without crop (Atari) the whole screen is squashed to 84x84; with crop (Mario) it is resized to
    84 wide x 110 high and rows 18:102 are kept.
    """
    img = frame.astype(np.float32)
    gray = img[:, :, 0] * 0.299 + img[:, :, 1] * 0.587 + img[:, :, 2] * 0.114
    size = (FRAME_SIZE, 110 if crop else FRAME_SIZE)
    resized = np.array(Image.fromarray(gray).resize(size, resample=Image.Resampling.BILINEAR), dtype=np.uint8)
    return resized[18:102, :] if crop else resized


class ProcessFrame84(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, crop: bool = False):
        super().__init__(env)
        self._crop = crop
        self.observation_space = gym.spaces.Box(0, 255, (FRAME_SIZE, FRAME_SIZE), np.uint8)

    def observation(self, observation):
        return process_frame84(observation, self._crop)


class FrameStack(gym.Wrapper):
    """Stack the last `k` frames channel-first, oldest first; a reset repeats the first frame k times."""

    def __init__(self, env: gym.Env, k: int = FRAME_STACK):
        super().__init__(env)
        h, w = env.observation_space.shape or (0, 0)
        self._stack = np.zeros((k, h, w), dtype=np.uint8)
        self.observation_space = gym.spaces.Box(0, 255, (k, h, w), np.uint8)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._stack[:] = obs
        return self._stack.copy(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._stack[:-1] = self._stack[1:]
        self._stack[-1] = obs
        return self._stack.copy(), reward, terminated, truncated, info


class ExtraTimeLimit(gym.Wrapper):
    """Truncate once more than `max_episode_steps` agent steps have passed (so at most max+1 steps)."""

    def __init__(self, env: gym.Env, max_episode_steps: int):
        super().__init__(env)
        self._max = max_episode_steps
        self._elapsed = 0

    def reset(self, **kwargs):
        self._elapsed = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._elapsed += 1
        if self._elapsed > self._max:
            truncated = True
        return obs, reward, terminated, truncated, info


class BinnedActions(gym.ActionWrapper):
    """Box actions as one Discrete choice among `bins`**dims combinations of evenly spaced values."""

    def __init__(self, env: gym.Env, bins: int):
        super().__init__(env)
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        axes = [np.linspace(lo, hi, bins) for lo, hi in zip(space.low.ravel(), space.high.ravel(), strict=True)]
        self.table = np.array(list(itertools.product(*axes)), dtype=space.dtype).reshape(-1, *space.shape)
        self.action_space = gym.spaces.Discrete(len(self.table))

    def action(self, action):
        return self.table[int(action)]


class BinnedHeads(gym.ActionWrapper):
    """Box actions as one head per dimension, each `bins` evenly spaced values (curiosity/algo/actions.py).

    The joint action is one integer in mixed radix (first dimension most significant); its digits
    are the heads' choices. Where BinnedActions' one categorical over bins**dims outcomes grows
    exponentially (5 bins over the Ant's 8 joints: 390 625 logits), the heads need bins * dims.
    """

    def __init__(self, env: gym.Env, bins: int):
        super().__init__(env)
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        # (dims, bins): row j holds joint j's values
        self.values = np.linspace(space.low.ravel(), space.high.ravel(), bins, axis=1).astype(space.dtype)
        self.action_heads = (bins,) * self.values.shape[0]
        self.action_space = gym.spaces.Discrete(bins ** self.values.shape[0])

    def action(self, action):
        digits = np.unravel_index(int(action), self.action_heads)
        return self.values[np.arange(len(digits)), digits].reshape(self.env.action_space.shape)
