"""The feature spaces phi(x) in which curiosity measures prediction error (docs/authors-code.md §3.3).

One module a feature space: `<kind>.py` defines one `FeatureSpace` subclass (base.py) whose `kind` is
the module's name, and `conf/feat/<kind>.yaml` makes it an option of the `feat` group. This file finds
them by their file names alone, so the config's validation lists them without loading torch.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING

from curiosity.config import ConfigError, FeatConfig

if TYPE_CHECKING:
    from curiosity.algo.actions import ActionHeads
    from curiosity.algo.features.base import FeatureSpace

NOT_A_SPACE = "base"  # what every feature space shares


def kinds() -> list[str]:
    """The feature spaces there are: feat.kind's valid values."""
    return sorted(p.stem for p in Path(__file__).parent.glob("[a-z]*.py") if p.stem != NOT_A_SPACE)


def space_class(kind: str) -> type[FeatureSpace]:
    if kind not in kinds():
        raise ConfigError(f"unknown feat.kind={kind!r}; valid: {', '.join(kinds())}")
    from curiosity.algo.features.base import FeatureSpace

    module = importlib.import_module(f"{__name__}.{kind}")
    found = [v for v in vars(module).values() if isinstance(v, type) and issubclass(v, FeatureSpace)
             and v.__module__ == module.__name__ and v.kind == kind]  # fmt: skip
    if len(found) != 1:
        raise TypeError(f"{module.__name__} must define one FeatureSpace subclass with kind = {kind!r}")
    return found[0]


def make_feature_space(cfg: FeatConfig, obs_shape, heads: ActionHeads, ob_std: float) -> FeatureSpace:
    return space_class(cfg.kind)(obs_shape, heads, cfg, ob_std)
