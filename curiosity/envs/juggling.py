"""env=juggling: the paper's Roboschool Juggling on PyBullet (the world: curiosity/envs/juggling_world.py).

Wrappers, innermost first: the world's 84x84 RGB frame -> its 2-D velocity command in
`action_bins` values per axis, every combination one action (5 x 5 = 25, the paper's) ->
grayscale (no resize needed) -> stack of 4. No action repeat (env.frame_skip=1, the paper's): one
agent step is the world's 8 physics steps (1/30 s), so frames = agent steps. The world's own limits end episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.wrappers import BinnedActions, FrameSkip, FrameStack, ProcessFrame84
from curiosity.schema import BALLS_LOST, BOUNCES


@dataclass
class JugglingConfig(EnvConfig):
    """The paper's Roboschool Juggling (one paddle, two balls) on PyBullet (curiosity/envs/juggling_world.py)."""

    kind: str = "juggling"
    action_bins: int = 5  # values per dimension of the paddle's 2-D velocity command: 5 x 5 = 25 actions (paper)
    tilt_degrees: float = 3.0  # the table's slope towards the paddle, which brings the balls back
    substeps: int = 8  # physics steps of 1/240 s per agent step, as Roboschool Pong (30 agent steps/s)
    max_lost: int = 3  # the episode ends when this many balls have passed the paddle (each is re-served)
    max_episode_steps: int = 10_000  # Roboschool Pong's time limit


GYM_ID = "curiosity/Juggling-v0"
if GYM_ID not in gym.registry:
    gym.register(GYM_ID, entry_point="curiosity.envs.juggling_world:JugglingTable", disable_env_checker=True)


def validate(cfg: JugglingConfig) -> None:
    if cfg.action_bins < 2:
        raise ConfigError(f"env.action_bins={cfg.action_bins}: the paddle command needs at least 2 values per axis")
    if not 0 < cfg.tilt_degrees <= 30:
        raise ConfigError(f"env.tilt_degrees={cfg.tilt_degrees} must be in (0, 30]: balls must roll back to the paddle")
    if cfg.substeps < 1 or cfg.max_lost < 1 or cfg.max_episode_steps < 1:
        raise ConfigError(
            f"env.substeps={cfg.substeps}, env.max_lost={cfg.max_lost} and "
            f"env.max_episode_steps={cfg.max_episode_steps} must be >= 1"
        )
    check_renderer("env=juggling", cfg, lambda: make_env(cfg))


_RENDERED: set[str] = set()  # the env configs that have drawn a frame in this process


def check_renderer(name: str, cfg, make) -> None:
    """Build the env and draw one frame now, so that PyBullet missing or failing fails before training.

    Once a process for each env config (a sweep's dry run validates every seed's job): one that drew a
    frame draws it again; a failure is not remembered."""
    if repr(cfg) in _RENDERED:
        return
    try:
        env = make()
        env.reset(seed=0)
        env.close()
    except ImportError as err:
        raise ConfigError(f"{name} needs PyBullet ({err}); run `bash install.sh`") from None
    except Exception as err:  # pybullet.error: the physics server or the TinyRenderer could not start
        raise ConfigError(f"{name}: PyBullet could not start or render ({type(err).__name__}: {err})") from None
    _RENDERED.add(repr(cfg))


def label(cfg: JugglingConfig) -> str:
    return "Juggling"


class JugglingStats(gym.Wrapper):
    """Per episode: bounces on the paddle (also the episode's extrinsic return) and balls lost."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            info["episode_extra"] = {BOUNCES: info["bounces"], BALLS_LOST: info["lost"]}
        return obs, reward, terminated, truncated, info


def make_env(cfg: JugglingConfig, render_mode: str | None = None) -> gym.Env:
    from curiosity.envs.juggling_world import JugglingTable

    env: gym.Env = JugglingTable(
        tilt_degrees=cfg.tilt_degrees,
        substeps=cfg.substeps,
        max_lost=cfg.max_lost,
        max_episode_steps=cfg.max_episode_steps,
        render_mode=render_mode,
    )
    env = JugglingStats(BinnedActions(env, cfg.action_bins))
    if cfg.frame_skip > 1:
        env = FrameSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    return FrameStack(env)
