"""Environment families behind one contract, so a new family plugs in without touching the trainer.

A family is a module with
  make_env(cfg, render_mode=None) -> gymnasium.Env  whose observations are uint8 (4, 84, 84) frame
      stacks and whose actions are Discrete (several heads: a wrapper's `action_heads` and the joint
      action in mixed radix, curiosity/algo/actions.py); on an episode's last step its info may carry
      `episode_extra`, which the trainer logs as env/<key>: lists pooled over the whole run
      (Montezuma's visited rooms), numbers averaged over recent episodes (the maze's success);
  validate(cfg)  raising ConfigError with the valid choices;
  label(cfg)     the short name used in MLflow tags (the game, the level).
Add it to FAMILIES and give it a config dataclass (curiosity/config.py) and a conf/env/ option.
This package never imports torch: its modules also run inside the env worker processes.
"""

from __future__ import annotations

import functools
import importlib
from types import ModuleType

import numpy as np

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs import juggling as _juggling  # noqa: F401 (registers curiosity/Juggling-v0)
from curiosity.envs import maze as _maze  # noqa: F401 (registers curiosity/Maze-v0 and curiosity/MazeTV-v0)
from curiosity.envs.vector import VecEnv, action_heads  # noqa: F401 (the trainer's import)

FAMILIES = {
    "atari": "curiosity.envs.atari",
    "mario": "curiosity.envs.mario",
    "pong2p": "curiosity.envs.pong2p",
    "maze": "curiosity.envs.maze",
    "juggling": "curiosity.envs.juggling",
    "ant": "curiosity.envs.ant",
    "gym": "curiosity.envs.gym_env",
}


def family(cfg: EnvConfig) -> ModuleType:
    if cfg.kind not in FAMILIES:
        raise ConfigError(f"unknown env.kind={cfg.kind!r}; valid: {', '.join(FAMILIES)}")
    return importlib.import_module(FAMILIES[cfg.kind])


def validate_env(cfg: EnvConfig) -> None:
    family(cfg).validate(cfg)


def env_label(cfg: EnvConfig) -> str:
    return family(cfg).label(cfg)


def env_fn(cfg: EnvConfig, render_mode: str | None = None):
    """A picklable zero-argument constructor (what the worker processes receive)."""
    return functools.partial(family(cfg).make_env, cfg, render_mode=render_mode)


def make_vec_env(cfg: EnvConfig, seeds: list[int], num_workers: int):
    """The batch of envs a run steps: a family's own vector env where it has one and the config picks
    it (Atari's `env.backend`, with `num_workers` threads), else VecEnv's worker processes."""
    own = getattr(family(cfg), "vector_env", None)
    return (own and own(cfg, seeds, num_workers)) or VecEnv(env_fn(cfg), seeds, num_workers)


def random_agent_obs_stats(cfg: EnvConfig, steps: int, seed: int) -> tuple[np.ndarray, float]:
    """Observation mean (per pixel and stack slot) and std (one scalar) of a uniform-random agent.

    As the reference's `random_agent_ob_mean_std`: one env (stepped by the run's own backend, so the
    statistics are of the frames it will train on), `steps` random actions plus the reset
    observation, resetting on episode end; std is the per-pixel std averaged over all pixels.
    """
    with make_vec_env(cfg, [seed], 0) as env:
        return obs_stats(env, steps, seed)


def obs_stats(env, steps: int, seed: int) -> tuple[np.ndarray, float]:
    """random_agent_obs_stats over a batch of one env (VecEnv's contract: it resets itself on episode end)."""
    rng = np.random.default_rng(seed)
    obs = env.reset()[0]
    total = np.zeros(obs.shape, np.float64)
    total_sq = np.zeros(obs.shape, np.float64)
    for i in range(steps + 1):
        if i:
            obs = env.step(np.array([rng.integers(env.num_actions)]))[0][0]
        x = obs.astype(np.float64)
        total += x
        total_sq += x * x
    n = steps + 1
    mean = total / n
    std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
    return mean.astype(np.float32), float(std.mean())
