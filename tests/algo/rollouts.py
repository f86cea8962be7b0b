"""Real rollouts of a counting env (tests/fake_env.py), for the update's end-to-end tests."""

from __future__ import annotations

import numpy as np
import torch

from curiosity.algo.agent import Agent
from curiosity.algo.rollout import RolloutCollector
from curiosity.config import FeatConfig
from curiosity.envs.vector import VecEnv
from tests.algo.test_rollout import stacked_counting_env

E, T, NA = 8, 16, 3  # 8 envs: one per minibatch at the default num_minibatches


def real_rollout(agent, seed=0):
    with VecEnv(stacked_counting_env, seeds=list(range(seed, seed + E)), num_workers=0) as venv:
        torch.manual_seed(seed)
        return RolloutCollector(venv, T, torch.device("cpu")).collect(agent)


def make_agent(kind: str, **feat) -> Agent:
    torch.manual_seed(0)
    return Agent((4, 84, 84), NA, FeatConfig(kind=kind, **feat), np.full((4, 84, 84), 100.0, np.float32), 50.0)
