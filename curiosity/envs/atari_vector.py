"""Atari stepped by ale-py's own vector env (`env.backend=vector`): C++ threads, preprocessing in C++.

The same contract as VecEnv (curiosity/envs/vector.py: same-step autoreset, raw episode returns and
lengths in agent steps) and the reference's settings as the Python path (curiosity/envs/atari.py)
has them: no sticky actions, the minimal action set, no-ops on reset, repeat 4 with a max over the
last two raw frames, 84x84 gray without crop, a stack of 4, the 4 500-step cap (+1), no life-loss
episodes, no fire reset, unclipped scores. What ale-py does its own way is listed in
docs/authors-code.md (§10, deviation 17): its frames are gray before the max and resized with OpenCV's
INTER_AREA (the reference: a max of RGB frames, float luma, Pillow bilinear), and it draws 0-30
no-ops where the reference draws 1-30. Its stacks start with black frames, which this adapter
replaces with the episode's first frame, as the reference's stack starts. Its pool gives no access
to the RAM, so Montezuma's room counter needs the Python path (`env.backend=auto` picks it there).
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from ale_py.vector_env import AtariVectorEnv

from curiosity.envs.atari import AtariConfig
from curiosity.envs.wrappers import FRAME_SIZE, FRAME_STACK

ALE_FRAME_CAP = 108_000  # ALE's own episode limit in raw frames, the Python path's backstop too


@functools.cache
def rom_name(game: str) -> str:
    """ale-py's ROM name of a Gymnasium game name (MontezumaRevenge -> montezuma_revenge)."""
    return gym.spec(f"{game}NoFrameskip-v4").kwargs["game"]


class AtariVecEnv:
    """`len(seeds)` Atari envs in ale-py's C++ pool of `threads` threads; env i is seeded with seeds[i]
    on the first reset, and each episode after continues that env's random stream."""

    def __init__(self, cfg: AtariConfig, seeds: list[int], threads: int):
        self.num_envs = len(seeds)
        self._seeds = np.asarray(seeds, np.int64) & 0x7FFFFFFF  # ale-py takes a seed as a C int, >= 0
        self._pool = AtariVectorEnv(
            rom_name(cfg.game),
            self.num_envs,
            num_threads=max(1, threads),
            max_num_frames_per_episode=min((cfg.max_episode_steps + 1) * cfg.frame_skip, ALE_FRAME_CAP),
            repeat_action_probability=cfg.sticky_actions,
            full_action_space=False,
            autoreset_mode="SameStep",  # as VecEnv: the step that ends an episode returns the reset observation
            img_height=FRAME_SIZE,
            img_width=FRAME_SIZE,
            grayscale=True,
            stack_num=FRAME_STACK,
            frameskip=cfg.frame_skip,
            maxpool=True,
            noop_max=cfg.noop_max + 1 if cfg.noop_max else 0,  # ale-py draws 0..noop_max-1 no-ops
            episodic_life=False,
            reward_clipping=False,
            use_fire_reset=False,
        )
        self.observation_shape: tuple[int, ...] = (FRAME_STACK, FRAME_SIZE, FRAME_SIZE)
        self.num_actions = len(self._pool.ale.get_action_set())  # the minimal action set
        self.action_heads = (self.num_actions,)
        self.obs = np.zeros((self.num_envs, *self.observation_shape), np.uint8)
        self._procs: list = []  # no worker processes: the pool's threads are the env's share of the cores
        self._return = np.zeros(self.num_envs, np.float64)
        self._length = np.zeros(self.num_envs, np.int64)

    def reset(self) -> np.ndarray:
        obs, _ = self._pool.reset(seed=self._seeds)
        self._return[:] = 0
        self._length[:] = 0
        self.obs = self._repeat_first_frame(obs)
        return self.obs

    def _repeat_first_frame(self, obs: np.ndarray) -> np.ndarray:
        """ale-py starts an episode's stack with black frames; the reference (baselines' FrameStack)
        repeats the episode's first frame, so the slots before it show it until it is pushed out."""
        for i in np.flatnonzero(self._length < FRAME_STACK - 1):
            first = FRAME_STACK - 1 - self._length[i]
            obs[i, :first] = obs[i, first]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._pool.send(np.asarray(actions, np.int64))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        obs, reward, terminated, truncated, info = self._pool.recv()
        assert (info["env_id"] == np.arange(self.num_envs)).all()  # the whole batch, in env order
        reward = reward.astype(np.float32)
        done = terminated | truncated
        self._return += reward
        self._length += 1
        episodes = [{"env": int(i), "return": float(self._return[i]), "length": int(self._length[i])}
                    for i in np.flatnonzero(done)]  # fmt: skip
        self._return[done] = 0
        self._length[done] = 0
        self.obs = self._repeat_first_frame(obs)
        return self.obs, reward, done, episodes

    def step(self, actions: np.ndarray):
        self.step_async(actions)
        return self.step_wait()

    def close(self) -> None:
        if not self._pool.closed:
            self._pool.close()
            del self._pool.ale  # the C++ pool and its threads go now, not whenever this object is collected

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
