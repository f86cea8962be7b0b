"""Rollout collection: num_envs x num_steps transitions with the current policy (reference §2.2).

Buffers are env-major, (num_envs, num_steps, ...), because minibatches are whole env segments.
Observations stay uint8. The final observation of a segment is kept as `last_obs` and becomes the
first observation of the next rollout (no transition is collected twice).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from curiosity.agent import Agent
from curiosity.envs import VecEnv
from curiosity.networks import sample_actions


@dataclass
class Rollout:
    obs: torch.Tensor  # (E, T, C, H, W) uint8: x_t
    last_obs: torch.Tensor  # (E, C, H, W) uint8: x_T, the observation after the last step
    actions: torch.Tensor  # (E, T) int64: a_t
    logp: torch.Tensor  # (E, T) log pi(a_t | x_t) at collection time
    values: torch.Tensor  # (E, T) V(x_t)
    last_values: torch.Tensor  # (E,) V(x_T)
    ext_rewards: torch.Tensor  # (E, T) raw game reward for a_t
    dones: torch.Tensor  # (E, T) the episode ended with a_t (x_{t+1} is a reset observation)
    episodes: list[dict] = field(default_factory=list)  # episodes that finished during this rollout
    env_seconds: float = 0.0  # time spent waiting for the envs

    @property
    def num_envs(self) -> int:
        return self.obs.shape[0]

    @property
    def num_steps(self) -> int:
        return self.obs.shape[1]


class RolloutCollector:
    def __init__(self, envs: VecEnv, num_steps: int, device: torch.device):
        self.envs = envs
        self.num_steps = num_steps
        self.device = device
        self.next_obs = torch.from_numpy(envs.reset().copy()).to(device)

    @torch.no_grad()
    def collect(self, agent: Agent) -> Rollout:
        e, t_max, dev = self.envs.num_envs, self.num_steps, self.device
        obs = torch.empty((e, t_max, *self.envs.observation_shape), dtype=torch.uint8, device=dev)
        actions = torch.empty((e, t_max), dtype=torch.int64, device=dev)
        logp = torch.empty((e, t_max), device=dev)
        values = torch.empty((e, t_max), device=dev)
        rewards = torch.empty((e, t_max), device=dev)
        dones = torch.empty((e, t_max), dtype=torch.bool, device=dev)
        episodes: list[dict] = []
        env_seconds = 0.0
        for t in range(t_max):
            obs[:, t] = self.next_obs
            logits, value = agent.policy(agent.obs_norm(self.next_obs))
            action = sample_actions(logits)
            start = time.perf_counter()
            self.envs.step_async(action.cpu().numpy())
            actions[:, t] = action
            logp[:, t] = torch.log_softmax(logits, dim=-1).gather(1, action[:, None]).squeeze(1)
            values[:, t] = value
            next_obs, reward, done, finished = self.envs.step_wait()
            env_seconds += time.perf_counter() - start
            self.next_obs = torch.from_numpy(next_obs).to(dev, copy=True)
            rewards[:, t] = torch.from_numpy(reward).to(dev)
            dones[:, t] = torch.from_numpy(done).to(dev)
            episodes += finished
        _, last_values = agent.policy(agent.obs_norm(self.next_obs))
        return Rollout(obs, self.next_obs.clone(), actions, logp, values, last_values, rewards, dones, episodes, env_seconds)
