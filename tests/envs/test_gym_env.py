"""curiosity/envs/gym_env.py: any Gymnasium env by id through the pixel contract, and its bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from mlflow import MlflowClient

from curiosity.config import ConfigError
from curiosity.envs import env_fn, validate_env
from curiosity.envs.gym_env import GymConfig
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, unnamed_metrics


@pytest.mark.parametrize(
    "cfg,actions",
    [
        (GymConfig(id="MiniWorld-FourRooms-v0"), 3),  # a MiniWorld built-in
        (GymConfig(id="ALE/Pong-v5"), 6),  # another package's env: ale-py
        (GymConfig(id="curiosity/MazeTV-v0"), 5),  # this project's maze, as any user would make it
        (GymConfig(id="CartPole-v1"), 2),  # vector observations: the pixels come from render()
    ],
)
def test_the_generic_family_gives_the_pixel_contract(cfg, actions):
    validate_env(cfg)
    env = env_fn(cfg)()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and env.action_space.n == actions
    obs, *_ = env.step(0)
    assert obs.std() > 1  # an image, not a blank
    env.close()


def test_continuous_actions_are_binned_per_dimension():
    env = env_fn(GymConfig(id="MountainCarContinuous-v0", action_bins=5))()
    binned = next(w for w in _chain(env) if hasattr(w, "table"))
    assert env.action_space.n == 5
    np.testing.assert_allclose(binned.table.ravel(), [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert binned.action(4)[0] == 1.0
    env.close()
    two_d = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
    from curiosity.envs.gym_env import BinnedActions

    class Stub(gym.Env):
        action_space = two_d
        observation_space = gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)

    table = BinnedActions(Stub(), 3).table
    assert table.shape == (9, 2) and table[5].tolist() == [0.0, 2.0]  # row-major: dim 0 slowest


def _chain(env):
    chain = [env]
    while hasattr(chain[-1], "env"):
        chain.append(chain[-1].env)
    return chain


@pytest.mark.parametrize(
    "overrides,message",
    [
        (["env=gym"], "env=gym needs env.id=<a registered Gymnasium id>"),
        (
            ["env=gym", "env.id=MiniWorld-FourRoom-v0"],
            "unknown Gymnasium env env.id='MiniWorld-FourRoom-v0'. Did you mean MiniWorld-FourRooms-v0",
        ),
        (["env=gym", "env.id=MountainCarContinuous-v0"], "has continuous actions Box.*set env.action_bins=<n >= 2>"),
        (
            ["env=gym", "env.id=MountainCarContinuous-v0", "env.action_bins=1"],
            "env.action_bins=1 must be 0 \\(discrete actions\\) or >= 2",
        ),
        (["env=gym", "env.id=ALE/Pong-v5", "env.action_bins=3"], "has discrete actions; drop it"),
        (["env=gym", "env.id=test/VectorOnly-v0"], "not an image, and cannot render rgb_array frames"),
    ],
)
def test_generic_family_bad_input(compose_cfg, overrides, message):
    if "test/VectorOnly-v0" not in gym.registry:
        gym.register("test/VectorOnly-v0", entry_point=VectorOnly)
    with pytest.raises(ConfigError, match=message):
        validate(compose_cfg(overrides))


class VectorOnly(gym.Env):
    """Vector observations and no rgb_array rendering: nothing to see."""

    metadata = {"render_modes": ["ansi"]}
    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Discrete(2)


@pytest.mark.slow
def test_a_run_on_a_gymnasium_env_by_id_logs_only_metrics_the_schema_names(compose_cfg, store):
    args = ["env=gym", "env.id=CartPole-v1", "scale=smoke", *PLUMBING, "env_workers=0", "threads=1", "progress=false"]
    assert train(validate(compose_cfg(args))) == "finished"
    client = MlflowClient(store)
    [run] = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    assert (run.data.tags["env_family"], run.data.tags["env"]) == ("gym", "CartPole-v1")
    assert {"ext/return_mean", "ext/episodes", "perf/sps"} <= set(run.data.metrics)  # CartPole's episodes are short
    assert not unnamed_metrics(run)
