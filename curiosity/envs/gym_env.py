"""Any registered Gymnasium env by id (`env=gym env.id=<id>`), through the paper's pixel contract.

Observations: the env's own when they are images (H x W x 3, H x W x 1 or H x W, uint8), else what
`render()` gives in rgb_array mode. Then: repeat `frame_skip` steps, keep the last -> 84x84
grayscale (Pillow bilinear, no crop) -> stack of 4, as the Atari family. Actions must be Discrete,
or Box with `env.action_bins` evenly spaced values per dimension (every combination is one action).
"""

from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.checks import at_least
from curiosity.envs.wrappers import BinnedActions, ExtraTimeLimit, FrameSkip, FrameStack, ProcessFrame84


@dataclass
class GymConfig(EnvConfig):
    """Any registered Gymnasium env with image observations (or rgb_array rendering), through the same
    preprocessing as the paper's families: 84x84 grayscale, stack of 4 (curiosity/envs/gym_env.py)."""

    kind: str = "gym"
    id: str = ""  # e.g. MiniWorld-FourRooms-v0, ALE/Pong-v5, curiosity/Maze-v0; module:id imports module first
    max_episode_steps: int = 0  # 0: the env's own time limit
    action_bins: int = 0  # continuous (Box) actions: this many values per dimension, all combinations; 0: none
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make


# Packages whose ids register on import (MiniWorld after the switch to headless rendering).
PLUGINS = ("ale_py", "curiosity.envs.maze_world")
MAX_JOINT_ACTIONS = 4096


def _import_plugins() -> None:
    for name in PLUGINS:
        try:
            importlib.import_module(name)
        except ImportError:
            pass


def _spec(env_id: str):
    _import_plugins()
    try:
        return gym.spec(env_id)
    except gym.error.Error:
        ids = [i for i in gym.registry if "-ram" not in i]
        close = difflib.get_close_matches(env_id, ids, n=3, cutoff=0.6)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(
            f"unknown Gymnasium env env.id={env_id!r}.{hint} Any registered id works (`module:id` imports the "
            f"module first); registered now: {len(ids)} ids, e.g. {', '.join(sorted(ids)[:5])}"
        ) from None


def is_image(space: gym.Space) -> bool:
    shape: tuple[int, ...] = tuple(getattr(space, "shape", None) or ())
    return (
        isinstance(space, gym.spaces.Box)
        and space.dtype == np.uint8
        and (len(shape) == 2 or (len(shape) == 3 and shape[-1] in (1, 3)))
    )


def validate(cfg: GymConfig) -> None:
    if not cfg.id:
        raise ConfigError("env=gym needs env.id=<a registered Gymnasium id>, e.g. env.id=MiniWorld-FourRooms-v0")
    at_least(cfg, max_episode_steps=0)
    if cfg.action_bins < 0 or cfg.action_bins == 1:
        raise ConfigError(f"env.action_bins={cfg.action_bins} must be 0 (discrete actions) or >= 2")
    _spec(cfg.id)
    try:
        env = make_env(cfg)
    except ConfigError:
        raise
    except Exception as err:  # the env's own constructor: a renderer, a missing asset, a bad kwarg
        raise ConfigError(f"env.id={cfg.id!r} could not be made ({type(err).__name__}: {err})") from None
    env.close()


def label(cfg: GymConfig) -> str:
    return cfg.id


class RenderObservation(gym.ObservationWrapper):
    """Replace a non-image observation by the rgb_array rendering of the same state."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        frame = _first_frame(env)
        self.observation_space = gym.spaces.Box(0, 255, frame.shape, np.uint8)

    def observation(self, observation):
        return np.asarray(self.env.render(), dtype=np.uint8)


def _first_frame(env: gym.Env) -> np.ndarray:
    env.reset(seed=0)
    frame: Any = env.render()
    if frame is None or np.ndim(frame) != 3:
        raise ConfigError(f"env.id={env.spec.id if env.spec else env!r}: render() gave no rgb_array image")
    return np.asarray(frame)


class LastFrame(gym.Wrapper):
    """render() for gameplay videos: the last image observation, for envs that cannot render themselves."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._frame: np.ndarray | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._frame = obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frame = obs
        return obs, reward, terminated, truncated, info

    def render(self):
        return self._frame


def _actions(env: gym.Env, cfg: GymConfig) -> gym.Env:
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        if cfg.action_bins:
            raise ConfigError(f"env.action_bins={cfg.action_bins} but env.id={cfg.id!r} has discrete actions; drop it")
        return env
    if isinstance(space, gym.spaces.Box):
        if not cfg.action_bins:
            raise ConfigError(
                f"env.id={cfg.id!r} has continuous actions {space}; set env.action_bins=<n >= 2> to discretise "
                "each dimension into n values"
            )
        if not np.all(np.isfinite(space.low)) or not np.all(np.isfinite(space.high)):
            raise ConfigError(f"env.id={cfg.id!r}: continuous actions {space} are unbounded; they cannot be binned")
        if cfg.action_bins ** int(np.prod(space.shape)) > MAX_JOINT_ACTIONS:
            raise ConfigError(
                f"env.action_bins={cfg.action_bins} over the {int(np.prod(space.shape))} dimensions of {space} gives "
                f"more than {MAX_JOINT_ACTIONS} joint actions; use fewer bins"
            )
        return BinnedActions(env, cfg.action_bins)
    raise ConfigError(f"env.id={cfg.id!r} has actions {space}; valid: Discrete, or Box with env.action_bins")


def make_env(cfg: GymConfig, render_mode: str | None = None) -> gym.Env:
    _spec(cfg.id)
    env = gym.make(cfg.id, **cfg.kwargs)
    own_pixels = is_image(env.observation_space)
    renders = "rgb_array" in env.metadata.get("render_modes", [])
    if not own_pixels and not renders:
        env.close()
        raise ConfigError(
            f"env.id={cfg.id!r} observes {env.observation_space}, not an image, and cannot render rgb_array frames; "
            "valid: image observations (H x W x 3 uint8) or an env with render_mode='rgb_array'"
        )
    if renders and (not own_pixels or render_mode == "rgb_array"):
        env.close()
        env = gym.make(cfg.id, render_mode="rgb_array", **cfg.kwargs)
    if not own_pixels:
        env = RenderObservation(env)
    env = _actions(env, cfg)
    if render_mode == "rgb_array" and not renders:
        env = LastFrame(env)
    if cfg.frame_skip > 1:
        env = FrameSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    env = FrameStack(env)
    return ExtraTimeLimit(env, cfg.max_episode_steps) if cfg.max_episode_steps else env
