"""curiosity/envs/maze.py: the family's observations and episode metrics, headless rendering, bad options."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from curiosity.config import ConfigError
from curiosity.envs import env_fn
from curiosity.envs.maze import MazeConfig
from curiosity.envs.maze_world import FORWARD, TV
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli


def test_the_family_observes_84x84_gray_stacks_and_reports_episode_metrics():
    env = env_fn(MazeConfig(tv=True, max_episode_steps=5))()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and obs.std() > 5  # a picture, not a blank
    for _ in range(4):
        _, _, _, truncated, info = env.step(TV)
    assert not truncated
    _, _, terminated, truncated, info = env.step(FORWARD)
    assert truncated and not terminated
    assert info["episode_extra"] == {"success": 0.0, "rooms_per_episode": 1, "visited_rooms": [1], "tv_presses": 4}
    env.close()


def test_headless_rendering_needs_no_display_and_a_failing_renderer_is_a_clear_error(tmp_path):
    code = (
        "from curiosity.envs.maze_world import NineRoomMaze; e = NineRoomMaze(); o, _ = e.reset(seed=0); "
        "print(o.shape, float(o.std()) > 5)"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYGLET_HEADLESS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.stdout.strip() == "(84, 84, 3) True", out.stderr[-2000:]
    # A real failure: pyglet told not to go headless, and no display to fall back on.
    out = cli(["env=maze", "scale=smoke"], cwd=tmp_path, env={**env, "PYGLET_HEADLESS": "0"})
    said = out.stdout + out.stderr
    assert out.returncode == 2
    assert "the 3-D renderer could not start (NoSuchDisplayException" in said
    assert "install.sh" in said and "xvfb-run" in said


def test_bad_maze_options_are_clear_errors(compose_cfg):
    with pytest.raises(ConfigError, match=r"env.room_size=2.0 must be >= 3"):
        validate(compose_cfg(["env=maze", "env.room_size=2"]))
    with pytest.raises(ConfigError, match=r"env.max_episode_steps=0 must be >= 1"):
        validate(compose_cfg(["env=maze", "env.max_episode_steps=0"]))
