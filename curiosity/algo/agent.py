"""The three networks trained together, and the curiosity losses they share.

The policy has its own CNN; the feature space and the dynamics model are separate networks with
disjoint parameters, so one Adam over all of them equals three optimisers on the same minibatches
(docs/authors-code.md §2.6).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import torch
from torch import nn

from curiosity.algo.actions import ActionHeads
from curiosity.algo.dynamics import prediction_error
from curiosity.algo.features import make_feature_space
from curiosity.algo.features.base import Encoding
from curiosity.algo.networks import ObsNormalizer, Policy
from curiosity.config import FeatConfig


def split_next(h: torch.Tensor, num_envs: int, num_steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows of `h` are [x_{e,t} for e, t] then [x_{e,last} for e]: return (h_t, h_{t+1}) as (E*T, ...) each.

    The next observation inside a segment is the following row; for the last step it is `last`.
    Episode boundaries are not masked: after a reset, the 'next' observation is the new episode's
    first one, as in the reference (death is just another transition, §2.2).
    """
    n = num_envs * num_steps
    cur = h[:n].reshape(num_envs, num_steps, *h.shape[1:])
    last = h[n:].reshape(num_envs, 1, *h.shape[1:])
    nxt = torch.cat([cur[:, 1:], last], dim=1)
    return h[:n], nxt.reshape(n, *h.shape[1:])


class Agent(nn.Module):
    def __init__(
        self,
        obs_shape,
        actions: ActionHeads | int | Sequence[int],
        feat: FeatConfig,
        ob_mean,
        ob_std: float,
        bf16: bool = False,
    ):
        """`actions`: the env's action heads (curiosity/algo/actions.py): their sizes, or one Discrete space's size."""
        super().__init__()
        self.heads = ActionHeads(actions)
        self.bf16 = bf16
        self.obs_norm = ObsNormalizer(obs_shape)
        self.obs_norm.set_stats(ob_mean, ob_std)
        self.policy = Policy(obs_shape, self.heads.width)
        self.features = make_feature_space(feat, obs_shape, self.heads, ob_std)
        self.dynamics = self.features.make_dynamics(obs_shape, self.heads)
        # Channels-last conv weights (with channels-last inputs, see ObsNormalizer) let oneDNN skip its
        # layout reorders (the optimisation epochs' speed-up: benchmarks/RESULTS.md); same math.
        self.to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # Module.to takes it; stubs lag

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalised observations, in bf16 under precision=bf16 where only convolutions read them.

        With rf and idf features, the policy's and the features' first convolutions are their only
        consumers, and autocast would round them to bf16 there anyway (once per network: twice for
        idf). A feature space that reads them otherwise says so (`convs_read_obs`), and they stay float32.
        """
        bf16 = self.bf16 and self.features.convs_read_obs
        return self.obs_norm(obs, torch.bfloat16 if bf16 else torch.float32)

    def autocast(self):
        """bfloat16 autocast for the network passes when precision=bf16 (callers cast outputs to float)."""
        device = next(self.parameters()).device.type
        return torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=self.bf16)

    def encode(self, x: torch.Tensor, num_envs: int, num_steps: int) -> tuple[Encoding, Encoding]:
        """Features of x_t and x_{t+1} for whole env segments.

        `x` holds the normalised observations of `num_envs` segments of `num_steps`, followed by
        their last observations (see split_next); one pass encodes both.
        """
        enc = self.features(x)
        phi, phi_next = split_next(enc.features, num_envs, num_steps)
        scale = enc.scale[: num_envs * num_steps] if enc.scale is not None else None
        return Encoding(phi, scale), Encoding(phi_next)

    def dynamics_error(self, phi: torch.Tensor, phi_next: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-sample forward-model error: the intrinsic reward, and the dynamics loss.

        Input and target pass through detach(): the dynamics loss never trains the features
        (docs/authors-code.md §9.3; with it, features would collapse and random features could not exist).
        """
        return prediction_error(self.dynamics(phi.detach(), actions), phi_next.detach())


class RandomAgent(nn.Module):
    """Uniform random actions through the same rollout path as PPO (zero logits, zero values)."""

    def __init__(self, actions: ActionHeads | int | Sequence[int]):
        super().__init__()
        self.heads = ActionHeads(actions)
        self.obs_norm = nn.Identity()

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        return obs

    def autocast(self):
        return contextlib.nullcontext()

    def policy(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(x.shape[0], self.heads.width, device=x.device), torch.zeros(x.shape[0], device=x.device)
