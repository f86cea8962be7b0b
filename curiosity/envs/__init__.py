"""Environment families behind one contract, so a new family plugs in without touching the trainer.

A family is one module of this package (docs/code.md, "Add an environment family") with
  a dataclass subclassing curiosity.config.EnvConfig: its keys, types and defaults, and a `kind`
      default naming the family (env.kind); Hydra's ConfigStore holds it as `schema/env/<kind>`,
      which the family's conf/env/<kind>.yaml composes;
  make_env(cfg, render_mode=None) -> gymnasium.Env  whose observations are uint8 (4, 84, 84) frame
      stacks and whose actions are Discrete (several heads: a wrapper's `action_heads` and the joint
      action in mixed radix, curiosity/algo/actions.py); on an episode's last step its info may carry
      `episode_extra`, keys the schema names (curiosity/schema.py: EPISODE_EXTRAS), which the trainer
      logs as env/<key>: lists pooled over the whole run (Montezuma's visited rooms), numbers averaged
      over recent episodes (the maze's success);
  validate(cfg)  raising ConfigError with the valid choices (env.frame_skip >= 1 is checked for all);
  label(cfg)     the short name used in MLflow tags (the game, the level);
  optionally vector_env(cfg, seeds, threads): its own batched stepping, or None for VecEnv's.
`families()` finds them: every module here that defines such a dataclass. A `<name>_world.py` module
is a family's simulation, imported only when an env is made (MiniWorld's opens a GL context).
This package never imports torch: its modules also run inside the env worker processes.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import pkgutil
from types import ModuleType

import numpy as np

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs import juggling as _juggling  # noqa: F401 (registers curiosity/Juggling-v0)
from curiosity.envs import maze as _maze  # noqa: F401 (registers curiosity/Maze-v0 and curiosity/MazeTV-v0)
from curiosity.envs.vector import VecEnv, action_heads  # noqa: F401 (the trainer's import)

WORLD_SUFFIX = "_world"


def config_class(module: ModuleType) -> type[EnvConfig] | None:
    """The family's config dataclass defined in `module`, or None where the module is not a family."""
    found = [v for v in vars(module).values() if isinstance(v, type) and issubclass(v, EnvConfig)
             and v.__module__ == module.__name__ and dataclasses.is_dataclass(v)]  # fmt: skip
    if len(found) > 1:
        raise TypeError(f"{module.__name__} defines {len(found)} env configs; a family module defines one")
    return found[0] if found else None


@functools.cache
def families() -> dict[str, str]:
    """Each family's kind -> its module's name. The dict is the registry: a test may add to it."""
    found = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.endswith(WORLD_SUFFIX):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        cls = config_class(module)
        if cls is not None:
            found[cls.kind] = module.__name__
    return found


def config_classes() -> dict[str, type[EnvConfig]]:
    """Each family's kind -> its config dataclass (what Hydra's `schema/env/<kind>` node is)."""
    classes = {kind: config_class(importlib.import_module(name)) for kind, name in families().items()}
    return {kind: cls for kind, cls in classes.items() if cls is not None}


def family(cfg: EnvConfig) -> ModuleType:
    if cfg.kind not in families():
        raise ConfigError(f"unknown env.kind={cfg.kind!r}; valid: {', '.join(families())}")
    return importlib.import_module(families()[cfg.kind])


def validate_env(cfg: EnvConfig) -> None:
    if cfg.frame_skip < 1:
        raise ConfigError(f"env.frame_skip={cfg.frame_skip} must be >= 1")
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
