"""The checks families share: numbers that must reach a bound, and a package that must import."""

from __future__ import annotations

import importlib

from curiosity.config import ConfigError, EnvConfig


def at_least(cfg: EnvConfig, **bounds: int) -> None:
    """Refuse every env key below its bound, naming each (`at_least(cfg, max_episode_steps=0)`)."""
    bad = [f"env.{key}={getattr(cfg, key)} must be >= {bound}" for key, bound in bounds.items()
           if getattr(cfg, key) < bound]  # fmt: skip
    if bad:
        raise ConfigError("; ".join(bad))


def importable(module: str, needs: str, cfg: EnvConfig) -> None:
    """Refuse env=<kind> where `module` (from the packages `needs` names) does not import."""
    try:
        importlib.import_module(module)
    except ImportError as err:
        raise ConfigError(f"env={cfg.kind} needs {needs} ({err}); run `bash install.sh`") from None
