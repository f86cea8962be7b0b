"""Atari on ale-py with the reference's semantics (docs/authors-code.md §5.1).

Innermost first: `<Game>NoFrameskip-v4` (frame skip 1, no sticky actions, minimal action set) ->
1-30 no-op raw frames on reset -> repeat 4 frames with a max over the last two -> 84x84 grayscale,
no crop -> stack of 4 -> episode cap of 4 500 agent steps (+1) -> Montezuma room counter.
No life-loss episodes, no fire reset and no reward clipping: the wrappers return the raw score, and
the trainer clips it only where it mixes it into the training reward.
"""

from __future__ import annotations

import difflib
import functools
from dataclasses import dataclass

import ale_py
import gymnasium as gym

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.checks import at_least
from curiosity.envs.wrappers import ExtraTimeLimit, FrameStack, MaxAndSkip, ProcessFrame84
from curiosity.schema import VISITED_ROOMS


@dataclass
class AtariConfig(EnvConfig):
    """`*NoFrameskip-v4` semantics as in the authors' code (docs/authors-code.md §5.1)."""

    kind: str = "atari"
    game: str = "Breakout"
    noop_max: int = 30
    frame_skip: int = 4
    max_episode_steps: int = 4500
    sticky_actions: float = 0.0  # repeat_action_probability; the reference uses none
    # What steps the envs: vector (ale-py's C++ pool, curiosity/envs/atari_vector.py), python (the
    # reference's wrappers in worker processes) or auto: vector, except for a game whose run reads the
    # RAM (Montezuma's rooms), which the pool does not expose.
    backend: str = "auto"


gym.register_envs(ale_py)


@functools.cache
def games() -> tuple[str, ...]:
    """Every ALE game ale-py ships a ROM for, by its Gymnasium name (Breakout, MontezumaRevenge, ...)."""
    suffix = "NoFrameskip-v4"
    return tuple(sorted(i[: -len(suffix)] for i in gym.registry if i.endswith(suffix) and "-ram" not in i))


def validate(cfg: AtariConfig) -> None:
    if cfg.game not in games():
        close = difflib.get_close_matches(cfg.game, games(), n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(f"unknown Atari game env.game={cfg.game!r}.{hint} Valid games: {', '.join(games())}")
    at_least(cfg, max_episode_steps=1, noop_max=0)
    if not 0.0 <= cfg.sticky_actions < 1.0:
        raise ConfigError(f"env.sticky_actions={cfg.sticky_actions} must be in [0, 1)")
    backend(cfg)  # refuses an unknown one
    if cfg.backend == "vector" and cfg.game in READS_RAM:
        raise ConfigError(f"env.backend=vector cannot count {cfg.game}'s rooms (ale-py's vector env gives no RAM); "
                          "use env.backend=auto or env.backend=python")  # fmt: skip


BACKENDS = ("auto", "vector", "python")
READS_RAM = ("MontezumaRevenge",)  # games whose episodes report what only the RAM tells (MontezumaRooms)


def backend(cfg: AtariConfig) -> str:
    """The backend that steps this run's envs: `env.backend`, with auto resolved."""
    if cfg.backend not in BACKENDS:  # never a silent fall-back to the Python path
        raise ConfigError(f"env.backend={cfg.backend!r}; valid: {', '.join(BACKENDS)}")
    if cfg.backend == "auto":
        return "python" if cfg.game in READS_RAM else "vector"
    return cfg.backend


def vector_env(cfg: AtariConfig, seeds: list[int], threads: int):
    """ale-py's vector env where this run's backend is it; None where the envs are Python's."""
    if backend(cfg) != "vector":
        return None
    from curiosity.envs.atari_vector import AtariVecEnv

    return AtariVecEnv(cfg, seeds, threads)


def label(cfg: AtariConfig) -> str:
    return cfg.game


class NoopReset(gym.Wrapper):
    """On reset, play 1..noop_max no-op raw frames (baselines NoopResetEnv), resetting again on game over."""

    def __init__(self, env: gym.Env, noop_max: int):
        super().__init__(env)
        self._noop_max = noop_max

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if self._noop_max == 0:
            return obs, info
        for _ in range(int(self.unwrapped.np_random.integers(1, self._noop_max + 1))):
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset()
        return obs, info


class MontezumaRooms(gym.Wrapper):
    """Track the rooms visited (RAM byte 3, reference MontezumaInfoWrapper) and report them at episode end."""

    ROOM_ADDRESS = 3

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._rooms: set[int] = set()

    def reset(self, **kwargs):
        self._rooms.clear()
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._rooms.add(int(self.unwrapped.ale.getRAM()[self.ROOM_ADDRESS]))
        if terminated or truncated:
            info["episode_extra"] = {VISITED_ROOMS: sorted(self._rooms)}
        return obs, reward, terminated, truncated, info


def make_env(cfg: AtariConfig, render_mode: str | None = None) -> gym.Env:
    # Without this, the emulator prints its version banner from every process that makes an env,
    # and, buffered on a pipe, after a run's last line.
    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    env = gym.make(
        f"{cfg.game}NoFrameskip-v4",
        repeat_action_probability=cfg.sticky_actions,
        full_action_space=False,
        render_mode=render_mode,
    )
    # The reference's own cap binds first; ALE's 108k-frame limit stays as a backstop.
    env = NoopReset(env, cfg.noop_max)
    env = MaxAndSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    env = FrameStack(env)
    env = ExtraTimeLimit(env, cfg.max_episode_steps)
    if cfg.game in READS_RAM:
        env = MontezumaRooms(env)
    return env
