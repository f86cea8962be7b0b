"""curiosity/envs/miniworld.py: a MiniWorld task by name, through the pixel contract, and its bad input."""

from __future__ import annotations

import numpy as np
import pytest
from mlflow import MlflowClient

from curiosity.config import ConfigError
from curiosity.envs import env_fn, validate_env
from curiosity.envs.miniworld import MiniWorldConfig, tasks
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, unnamed_metrics


def test_a_task_by_name_is_seen_first_person_as_84x84_gray_stacks():
    cfg = MiniWorldConfig(task="Hallway")
    validate_env(cfg)
    env = env_fn(cfg)()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and env.action_space.n == 3  # turn left, right, forward
    assert (obs[0] == obs[3]).all()  # the reset frame repeated
    obs, reward, terminated, truncated, _ = env.step(2)
    assert obs.std() > 1 and not (obs[2] == obs[3]).all()  # a real view, and stepping forward changes it
    env.close()


def test_an_unknown_task_lists_the_tasks_and_a_negative_limit_is_refused():
    assert {"Hallway", "FourRooms", "TMaze", "Maze"} <= set(tasks())
    with pytest.raises(ConfigError, match=r"unknown env.task='Hallways'; valid: .*Hallway, Maze"):
        validate_env(MiniWorldConfig(task="Hallways"))
    with pytest.raises(ConfigError, match="env.max_episode_steps=-1 must be >= 0"):
        validate_env(MiniWorldConfig(max_episode_steps=-1))


@pytest.mark.slow
def test_a_run_trains_into_mlflow_with_only_the_metrics_the_schema_names(compose_cfg, store):
    args = ["env=miniworld", "env.task=Hallway", "env.max_episode_steps=20", "scale=smoke", *PLUMBING,
            "env_workers=0", "threads=1", "progress=false"]  # fmt: skip
    assert train(validate(compose_cfg(args))) == "finished"
    client = MlflowClient(store)
    [run] = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    assert (run.data.tags["env_family"], run.data.tags["env"]) == ("miniworld", "MiniWorld-Hallway")
    assert {"ext/return_mean", "ext/length_mean"} <= set(run.data.metrics) and not unnamed_metrics(run)
    assert run.data.metrics["ext/length_mean"] <= 21  # the cap: 20 steps (+1, as every family's)
