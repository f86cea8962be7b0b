"""An env family for fault tests: real Atari, with a NaN reward or a crash injected after some steps.

Registered by the tests as families()['faulty_atari'] (see tests/run/conftest.py); in-process envs only
(env_workers=0), so every env of the batch counts its own steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

from curiosity.envs import atari
from curiosity.envs.atari import AtariConfig


@dataclass
class FaultyAtariConfig(AtariConfig):
    kind: str = "faulty_atari"
    nan_after: int = 0  # agent steps after which every reward is NaN (0: never)
    crash_after: int = 0  # agent steps after which step() raises, while crash_file exists (0: never)
    crash_file: str = ""


class Faults(gym.Wrapper):
    def __init__(self, env: gym.Env, cfg: FaultyAtariConfig):
        super().__init__(env)
        self.cfg, self.steps = cfg, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.cfg.nan_after and self.steps > self.cfg.nan_after:
            reward = float("nan")
        if self.cfg.crash_after and self.steps > self.cfg.crash_after and Path(self.cfg.crash_file).exists():
            raise RuntimeError("injected env crash")
        return obs, reward, terminated, truncated, info


def make_env(cfg: FaultyAtariConfig, render_mode: str | None = None) -> gym.Env:
    return Faults(atari.make_env(cfg, render_mode), cfg)


validate = atari.validate
label = atari.label
