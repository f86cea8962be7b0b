"""Super Mario Bros on gym-super-mario-bros / nes-py, with the reference's semantics (docs/authors-code.md §5.2).

The reference plays retro's SuperMarioBros-Nes from a level's start state: an episode covers all
lives and goes on through the following levels until game over. Wrappers, innermost first: the
14-button-combination action set -> repeat 4 frames, keep the last -> crop the NES overscan to
retro's 224x240 -> grayscale, 84 wide x 110 high, rows 18:102 -> stack of 4; the extrinsic reward
(for evaluation only) is the increase of the furthest x reached in the current level.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.checks import at_least, importable
from curiosity.envs.wrappers import ExtraTimeLimit, FrameSkip, FrameStack, ProcessFrame84
from curiosity.schema import LEVELS


@dataclass
class MarioConfig(EnvConfig):
    """Super Mario Bros on nes-py, with the reference's semantics (docs/authors-code.md §5.2)."""

    kind: str = "mario"
    level: str = "1-1"  # <world>-<stage>: where each episode starts; play continues to the next levels
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (episodes end at game over)


# reference LimitedDiscreteActions over the NES buttons: none, UP, DOWN, LEFT, RIGHT, B, A, B+A,
# LEFT+B, LEFT+A, LEFT+B+A, RIGHT+B, RIGHT+A, RIGHT+B+A
ACTIONS = [
    ["NOOP"], ["up"], ["down"], ["left"], ["right"], ["B"], ["A"], ["B", "A"],
    ["left", "B"], ["left", "A"], ["left", "B", "A"], ["right", "B"], ["right", "A"], ["right", "B", "A"],
]  # fmt: skip
LEVEL = re.compile(r"^([1-8])-([1-4])$")


def validate(cfg: MarioConfig) -> None:
    if not LEVEL.match(cfg.level):
        raise ConfigError(f"unknown Mario level env.level={cfg.level!r}; valid: 1-1 .. 8-4 (<world 1-8>-<stage 1-4>)")
    at_least(cfg, max_episode_steps=0)
    importable("gym_super_mario_bros", "gym-super-mario-bros and nes-py", cfg)


def label(cfg: MarioConfig) -> str:
    return f"Mario-{cfg.level}"


def _start_at(world: int, stage: int, render_mode):
    """The full game, started at (world, stage): single-stage only while the emulator boots.

    gym-super-mario-bros ends a single-stage episode at the first death or flag; the reference's
    retro state plays on through lives and levels, so after writing the start level into RAM the
    env is switched back to whole-game semantics (episode end = game over).
    """
    from gym_super_mario_bros.smb_env import SuperMarioBrosEnv

    class FromLevel(SuperMarioBrosEnv):
        _booting = True

        @property
        def is_single_stage_env(self):
            return self._booting

    env = FromLevel(target=(world, stage), render_mode=render_mode)
    env._booting = False
    return env


class JoypadActions(gym.ActionWrapper):
    """Discrete(14) -> the NES controller bitmask of each button combination."""

    def __init__(self, env: gym.Env, combos: list[list[str]]):
        super().__init__(env)
        from nes_py.wrappers import JoypadSpace

        buttons = JoypadSpace._button_map
        self.masks = [sum(buttons[b] for b in combo) for combo in combos]
        self.action_space = gym.spaces.Discrete(len(combos))

    def action(self, action):
        return self.masks[int(action)]


class RetroScreen(gym.ObservationWrapper):
    """nes-py renders the full 240x256 NES screen; retro's core, which the reference used, drops 8 pixels of
    overscan on every side (224x240). Copying here also detaches the frame from the emulator's buffer."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(0, 255, (224, 240, 3), np.uint8)

    def observation(self, observation):
        return np.array(observation[8:232, 8:248])


class XProgressReward(gym.Wrapper):
    """Reward = increase of the furthest x reached in the current level (reference MarioXReward).

    On a level change the reward is 0 and the furthest x restarts. The levels visited so far in the
    episode are reported (episode_extra: levels), e.g. ['1-1', '1-2'].
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._level = None
        self._max_x = 0
        self._levels: set[str] = set()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._level = (info["world"], info["stage"])
        self._max_x = info["x_pos"]
        self._levels = {f"{info['world']}-{info['stage']}"}
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        level = (info["world"], info["stage"])
        if level != self._level:
            self._level, self._max_x, reward = level, info["x_pos"], 0.0
            self._levels.add(f"{level[0]}-{level[1]}")
        else:
            reward = float(max(0, info["x_pos"] - self._max_x))
            self._max_x = max(self._max_x, info["x_pos"])
        # On every step, so that an outer time limit's last step carries it too.
        info["episode_extra"] = {LEVELS: sorted(self._levels)}
        return obs, reward, terminated, truncated, info


def make_env(cfg: MarioConfig, render_mode: str | None = None) -> gym.Env:
    level = LEVEL.match(cfg.level)
    assert level is not None, "validate() checked env.level"
    world, stage = (int(x) for x in level.groups())
    env = _start_at(world, stage, render_mode)
    env = JoypadActions(env, ACTIONS)
    env = XProgressReward(env)
    env = FrameSkip(env, cfg.frame_skip)
    env = RetroScreen(env)
    env = ProcessFrame84(env, crop=True)
    env = FrameStack(env)
    return ExtraTimeLimit(env, cfg.max_episode_steps) if cfg.max_episode_steps else env
