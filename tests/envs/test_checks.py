"""curiosity/envs/checks.py: the checks families share name each bad key, and the package to install."""

from __future__ import annotations

import pytest

from curiosity.config import ConfigError
from curiosity.envs.checks import at_least, importable
from curiosity.envs.mario import MarioConfig


def test_every_key_below_its_bound_is_named_in_one_line():
    cfg = MarioConfig(max_episode_steps=-1, frame_skip=0)
    with pytest.raises(ConfigError, match=r"^env.max_episode_steps=-1 must be >= 0; env.frame_skip=0 must be >= 1$"):
        at_least(cfg, max_episode_steps=0, frame_skip=1)
    at_least(MarioConfig(), max_episode_steps=0, frame_skip=1)  # the defaults pass


def test_a_package_that_does_not_import_names_the_family_and_what_to_install():
    with pytest.raises(
        ConfigError, match=r"env=mario needs nes-py \(No module named 'no_such_module'\); run `bash install.sh`"
    ):
        importable("no_such_module", "nes-py", MarioConfig())
    importable("numpy", "numpy", MarioConfig())
