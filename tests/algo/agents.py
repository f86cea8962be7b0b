"""A small agent and a fake rollout for the network tests: 4x84x84 observations, 6 actions."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from curiosity.algo.agent import Agent
from curiosity.algo.rollout import Rollout
from curiosity.config import FeatConfig

OBS = (4, 84, 84)


NA = 6


def make_agent(kind: str, **feat) -> Agent:
    torch.manual_seed(0)
    mean = np.full(OBS, 100.0, np.float32)
    return Agent(OBS, NA, FeatConfig(kind=kind, **feat), mean, 50.0)


def fake_rollout(e=4, t=5, seed=0) -> Rollout:
    g = torch.Generator().manual_seed(seed)
    return Rollout(
        frames=torch.randint(0, 256, (e, t + OBS[0], *OBS[1:]), dtype=torch.uint8, generator=g),
        starts=torch.full((e, t + 1), -1),
        actions=torch.randint(0, NA, (e, t), generator=g),
        logp=torch.full((e, t), -math.log(NA)),
        values=torch.zeros(e, t),
        last_values=torch.zeros(e),
        ext_rewards=torch.zeros(e, t),
        dones=torch.zeros(e, t, dtype=torch.bool),
    )


def grads(module: nn.Module) -> list:
    return [p.grad for p in module.parameters() if p.requires_grad]


def backward_of(agent: Agent, which: str):
    agent.zero_grad(set_to_none=True)
    x = agent.obs_norm(torch.randint(0, 256, (2 * 3 + 2, *OBS), dtype=torch.uint8))
    actions = torch.randint(0, NA, (6,))
    enc, enc_next = agent.encode(x, 2, 3)
    if which == "dynamics":
        loss = agent.dynamics_error(enc.features, enc_next.features, actions).mean()
    elif which == "aux":
        loss = agent.features.aux_loss(enc, enc_next, actions, x[:6]).mean()
    else:
        logits, value = agent.policy(x[:6])
        loss = logits.sum() + value.sum()
    loss.backward()
