"""curiosity/envs/juggling.py: the 25 actions, and the PyBullet families' bad options as clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from curiosity.config import ConfigError
from curiosity.envs import action_heads, juggling
from curiosity.envs.juggling import JugglingConfig
from curiosity.envs.wrappers import BinnedActions
from curiosity.study.validation import validate
from tests.conftest import cli


def test_25_actions_map_to_the_paddles_velocity_command_and_move_it():
    env = juggling.make_env(JugglingConfig())
    assert env.action_space.n == 25 and action_heads(env) == (25,)
    binned = env.env.env.env  # FrameStack -> ProcessFrame84 -> JugglingStats -> BinnedActions
    assert isinstance(binned, BinnedActions)
    values = [-1.0, -0.5, 0.0, 0.5, 1.0]
    for a in range(25):
        assert binned.action(a).tolist() == [values[a // 5], values[a % 5]]
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and obs.std() > 5
    world = env.unwrapped
    x0, y0 = world.paddle_position()
    for _ in range(5):
        env.step(24)  # (+1, +1): right and up the table
    x1, y1 = world.paddle_position()
    assert x1 - x0 > 0.1 and y1 - y0 > 0.1
    env.close()


def test_bad_juggling_and_ant_options_are_clear_errors(compose_cfg):
    with pytest.raises(ConfigError, match=r"env.action_bins=1: the paddle command needs at least 2"):
        validate(compose_cfg(["env=juggling", "env.action_bins=1"]))
    with pytest.raises(ConfigError, match=r"env.tilt_degrees=0.0 must be in \(0, 30\]"):
        validate(compose_cfg(["env=juggling", "env.tilt_degrees=0"]))
    with pytest.raises(ConfigError, match=r"env.action_bins=1: each joint needs at least 2"):
        validate(compose_cfg(["env=ant", "env.action_bins=1"]))
    with pytest.raises(ConfigError, match=r"env.camera_distance=0.0 must be > 0"):
        validate(compose_cfg(["env=ant", "env.camera_distance=0"]))


def test_an_unknown_option_or_a_broken_pybullet_stops_before_training(tmp_path):
    out = cli(["env=juggling", "scale=smoke", "env.paddles=2"], cwd=tmp_path)
    assert out.returncode != 0 and "paddles" in out.stderr and "Traceback" not in out.stderr
    # PyBullet unimportable, as in a broken install: a one-line error, nothing trained, no run made.
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "pybullet.py").write_text("raise ImportError('libpybullet could not be loaded')\n")
    out = cli(["env=ant", "scale=smoke"], cwd=tmp_path, env={**__import__("os").environ, "PYTHONPATH": str(broken)})
    said = out.stdout + out.stderr
    assert out.returncode == 2, said[-2000:]
    assert "env=ant needs PyBullet (libpybullet could not be loaded); run `bash install.sh`" in said
    assert not (tmp_path / "mlflow.db").exists()
