"""env=miniworld: any Farama MiniWorld task by name (`env.task=Hallway`, FourRooms, TMaze, Maze, ...),
first-person 84x84, through the generic family's pixel contract (curiosity/envs/gym_env.py).

The paper's own 3-D maze is env=maze (curiosity/envs/maze.py); this family opens MiniWorld's other
tasks, sparse-reward navigation among them, with MiniWorld's defaults: each task's own time limit and
reward, its three (or more) discrete actions, and no domain randomisation.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import gymnasium as gym

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs import gym_env
from curiosity.envs.checks import at_least, importable

PREFIX, SUFFIX = "MiniWorld-", "-v0"
HEADLESS = "curiosity.envs.maze_world"  # imports MiniWorld for headless (EGL) rendering, registering its ids


@dataclass
class MiniWorldConfig(EnvConfig):
    """A Farama MiniWorld task by name, first-person 84x84 (curiosity/envs/miniworld.py)."""

    kind: str = "miniworld"
    task: str = "FourRooms"  # MiniWorld-<task>-v0: Hallway, OneRoom, TMaze, YMaze, FourRooms, Maze, Sidewalk, ...
    max_episode_steps: int = 0  # 0: the task's own time limit
    domain_rand: bool = False  # MiniWorld's randomised textures, lighting and field of view, per episode


def tasks() -> list[str]:
    importlib.import_module(HEADLESS)
    ids = (i for i in gym.registry if i.startswith(PREFIX) and i.endswith(SUFFIX))
    return sorted(i[len(PREFIX) : -len(SUFFIX)] for i in ids)


def as_gym(cfg: MiniWorldConfig) -> gym_env.GymConfig:
    """The same env as `env=gym env.id=MiniWorld-<task>-v0`, rendered at 84x84 so that no resize is needed."""
    return gym_env.GymConfig(id=f"{PREFIX}{cfg.task}{SUFFIX}", frame_skip=cfg.frame_skip,
                             max_episode_steps=cfg.max_episode_steps,
                             kwargs={"obs_width": 84, "obs_height": 84, "domain_rand": cfg.domain_rand})  # fmt: skip


def make_env(cfg: MiniWorldConfig, render_mode: str | None = None) -> gym.Env:
    importlib.import_module(HEADLESS)
    return gym_env.make_env(as_gym(cfg), render_mode)


def validate(cfg: MiniWorldConfig) -> None:
    importable(HEADLESS, "miniworld (Farama MiniWorld)", cfg)
    if cfg.task not in tasks():
        raise ConfigError(f"unknown env.task={cfg.task!r}; valid: {', '.join(tasks())}")
    at_least(cfg, max_episode_steps=0)
    gym_env.validate(as_gym(cfg))


def label(cfg: MiniWorldConfig) -> str:
    return f"{PREFIX}{cfg.task}"
