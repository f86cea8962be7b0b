"""What every feature space shares: the `Encoding` it returns and the questions the agent asks of it.

Each takes the normalised observation and returns an `Encoding`: the features the dynamics model
predicts, plus what its own loss needs. `aux_loss` is the feature space's own training loss per
sample (zero for the fixed spaces); the dynamics loss never reaches these parameters (§3.6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from curiosity.algo.actions import ActionHeads
from curiosity.algo.dynamics import MLPDynamics
from curiosity.algo.networks import SmallConvNet
from curiosity.config import FeatConfig


@dataclass
class Encoding:
    features: torch.Tensor  # (B, D), or (B, C, H, W) for pixels
    scale: torch.Tensor | None = None  # VAE posterior scale


class FeatureSpace(nn.Module):
    """phi(x), and what the agent needs to know of it: its own loss, whether the rollout's features can
    be reused in every epoch, whether only convolutions read the observations, and the dynamics model
    that predicts it."""

    kind: ClassVar[str]  # its module's name and feat.kind's value
    # Whether only convolutions read the normalised observations: under bf16 they are then passed in
    # bf16, as autocast would round them at each first convolution anyway.
    convs_read_obs: ClassVar[bool] = True
    # True when phi(x) is fixed and costly: the rollout's features are then reused in every epoch.
    reuse_features: bool = False
    # Whether feat.layernorm means something here: a parameter-free layer norm of its features.
    takes_layernorm: ClassVar[bool] = False

    def __init__(self, obs_shape, heads: ActionHeads, cfg: FeatConfig, ob_std: float):
        super().__init__()
        self.dim = cfg.dim

    def forward(self, x: torch.Tensor) -> Encoding:
        raise NotImplementedError

    def aux_loss(self, enc: Encoding, enc_next: Encoding, actions: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], device=x.device)

    def make_dynamics(self, obs_shape, heads: ActionHeads) -> nn.Module:
        """The forward model of phi: an MLP over `dim` features (pixels: a U-Net, curiosity/algo/features/pixels.py)."""
        return MLPDynamics(self.dim, heads)


class Embedding(nn.Module):
    """small_convnet to `dim` features, with the optional non-affine batch norm (batch statistics always)."""

    def __init__(self, obs_shape, cfg: FeatConfig, out_dim: int | None = None, layernorm: bool = False):
        super().__init__()
        self.cnn = SmallConvNet(obs_shape, out_dim or cfg.dim, layernorm=layernorm)
        # Reference §9.2: BN on the embedding output, no learned scale or shift, batch stats at all times.
        self.bn = nn.BatchNorm1d(out_dim or cfg.dim, affine=False, track_running_stats=False) if cfg.batchnorm else None

    def forward(self, x):
        h = self.cnn(x)
        return self.bn(h) if self.bn is not None else h
