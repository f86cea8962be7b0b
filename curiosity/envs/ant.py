"""env=ant: the paper's Roboschool Ant on PyBullet's AntBulletEnv-v0 (pybullet-envs-gymnasium), from pixels.

Roboschool is abandoned and the authors did not release their Ant setup (docs/authors-code.md §5.4);
PyBullet's Ant is Roboschool's, ported to the same engine: 8 torque-controlled joints, a flat
stadium whose track runs along +x (the walk target is 1 km down it), an episode ending when the
torso falls or after 1000 steps. Wrappers, innermost first:

- observations: PyBullet's follow camera (3 m behind, 30 degrees down, aimed at the torso every
  frame) rendered at 84x84 by the CPU TinyRenderer, instead of the 28 joint and contact readings;
- actions: each joint's torque command in `action_bins` evenly spaced values of [-1, 1], one
  categorical head per joint (8 heads of 5: 40 logits where one categorical would need 390 625),
  the joint action in mixed radix (curiosity/algo/actions.py); the paper says only that it discretised;
- grayscale (no resize needed) -> stack of 4. No action repeat (env.frame_skip=1): the env's own
  step is 4 physics steps (1/60 s), so frames = agent steps.

Metrics, for evaluation only: the distance travelled along the track and, since a curious ant may
walk any way, the displacement from the start; the episode length is ext/length_mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.juggling import check_renderer
from curiosity.envs.wrappers import BinnedHeads, FrameSkip, FrameStack, ProcessFrame84
from curiosity.schema import DISPLACEMENT, DISTANCE


@dataclass
class AntConfig(EnvConfig):
    """The paper's Roboschool Ant: PyBullet's AntBulletEnv-v0 from pixels (curiosity/envs/ant.py)."""

    kind: str = "ant"
    action_bins: int = 5  # torque values per joint, one categorical head per joint (8 heads)
    camera_distance: float = 3.0  # metres from the torso; the camera follows the ant
    camera_yaw: float = 0.0  # degrees, as pybullet-envs' own follow camera
    camera_pitch: float = -30.0
    max_episode_steps: int = 1000  # the env's own limit (it also ends an episode when the ant falls)


GYM_ID = "AntBulletEnv-v0"


def validate(cfg: AntConfig) -> None:
    if cfg.action_bins < 2:
        raise ConfigError(f"env.action_bins={cfg.action_bins}: each joint needs at least 2 torque values")
    if cfg.camera_distance <= 0 or not -90 < cfg.camera_pitch < 90 or cfg.max_episode_steps < 1:
        raise ConfigError(
            f"env.camera_distance={cfg.camera_distance} must be > 0, env.camera_pitch={cfg.camera_pitch} within "
            f"(-90, 90) degrees and env.max_episode_steps={cfg.max_episode_steps} >= 1"
        )
    check_renderer("env=ant", cfg, lambda: make_env(cfg))


def label(cfg: AntConfig) -> str:
    return "Ant"


class FollowCamera(gym.ObservationWrapper):
    """The env's rgb_array render (its camera aims at the torso) as the observation."""

    def __init__(self, env: gym.Env, cfg: AntConfig, size: int = 84):
        super().__init__(env)
        base: Any = env.unwrapped  # AntBulletEnv: its camera settings are plain attributes
        base._render_width = base._render_height = size
        base._cam_dist, base._cam_yaw, base._cam_pitch = cfg.camera_distance, cfg.camera_yaw, cfg.camera_pitch
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)

    def observation(self, observation):
        return np.asarray(self.env.render(), np.uint8)


class AntStats(gym.Wrapper):
    """Per episode: the torso's progress along the track (+x) and its displacement from the start."""

    def torso(self) -> np.ndarray:
        robot: Any = self.env.unwrapped.get_wrapper_attr("robot")
        return np.asarray(robot.body_real_xyz[:2], np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._start = self.torso()
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            moved = self.torso() - self._start
            info["episode_extra"] = {DISTANCE: float(moved[0]), DISPLACEMENT: float(math.hypot(*moved))}
        return obs, reward, terminated, truncated, info


def make_env(cfg: AntConfig, render_mode: str | None = None) -> gym.Env:
    import pybullet_envs_gymnasium  # noqa: F401 (registers the Bullet ids)

    env = gym.make(GYM_ID, render_mode="rgb_array", max_episode_steps=cfg.max_episode_steps, disable_env_checker=True)
    env = AntStats(BinnedHeads(FollowCamera(env, cfg), cfg.action_bins))
    if cfg.frame_skip > 1:
        env = FrameSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    return FrameStack(env)
