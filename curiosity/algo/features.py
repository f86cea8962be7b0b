"""The four feature spaces phi(x) in which curiosity measures prediction error (docs/authors-code.md §3.3).

Each takes the normalised observation and returns an `Encoding`: the features the dynamics model
predicts, plus what its own loss needs. `aux_loss` is the feature space's own training loss per
sample (zero for the fixed spaces); the dynamics loss never reaches these parameters (§3.6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from curiosity.algo.actions import ActionHeads
from curiosity.algo.networks import SmallConvNet, fc, glorot_, leaky_relu
from curiosity.config import Feat, FeatConfig


@dataclass
class Encoding:
    features: torch.Tensor  # (B, D), or (B, C, H, W) for pixels
    scale: torch.Tensor | None = None  # VAE posterior scale


class FeatureSpace(nn.Module):
    # True when phi(x) is fixed and costly: the rollout's features are then reused in every epoch.
    reuse_features: bool = False

    def forward(self, x: torch.Tensor) -> Encoding:
        raise NotImplementedError

    def aux_loss(self, enc: Encoding, enc_next: Encoding, actions: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], device=x.device)


class _Embedding(nn.Module):
    """small_convnet to `dim` features, with the optional non-affine batch norm (batch statistics always)."""

    def __init__(self, obs_shape, cfg: FeatConfig, out_dim: int | None = None, layernorm: bool = False):
        super().__init__()
        self.cnn = SmallConvNet(obs_shape, out_dim or cfg.dim, layernorm=layernorm)
        # Reference §9.2: BN on the embedding output, no learned scale or shift, batch stats at all times.
        self.bn = nn.BatchNorm1d(out_dim or cfg.dim, affine=False, track_running_stats=False) if cfg.batchnorm else None

    def forward(self, x):
        h = self.cnn(x)
        return self.bn(h) if self.bn is not None else h


class RandomFeatures(FeatureSpace):
    """RF: a randomly initialised CNN, never trained (reference `feat_learning=none`)."""

    def __init__(self, obs_shape, heads: ActionHeads, cfg: FeatConfig):
        super().__init__()
        self.embed = _Embedding(obs_shape, cfg, layernorm=cfg.layernorm)
        self.embed.requires_grad_(False)
        # Batch norm makes phi depend on the batch it is computed in, so reused features would differ.
        self.reuse_features = not cfg.batchnorm

    def forward(self, x):
        return Encoding(self.embed(x))


class InverseDynamicsFeatures(FeatureSpace):
    """IDF: the CNN is trained to predict a_t from (phi(x_t), phi(x_{t+1})), and by nothing else."""

    def __init__(self, obs_shape, heads: ActionHeads, cfg: FeatConfig):
        super().__init__()
        self.embed = _Embedding(obs_shape, cfg, layernorm=cfg.layernorm)
        self.heads = heads
        self.head = nn.Sequential(fc(2 * cfg.dim, 512), nn.ReLU(), fc(512, heads.width))

    def forward(self, x):
        return Encoding(self.embed(x))

    def aux_loss(self, enc, enc_next, actions, x):
        logits = self.head(torch.cat([enc.features, enc_next.features], dim=-1))
        return self.heads.cross_entropy(logits.float(), actions)


class VAEFeatures(FeatureSpace):
    """VAE: phi(x) is the posterior mean; trained by the negative ELBO on x_t (reference `VAE`).

    Spherical (the default, 'vaesph'): one learned pixel scale shared by all pixels; otherwise the
    decoder outputs a per-pixel scale too. The target is dequantised: (obs + U[0,1) - mean) / std.
    """

    def __init__(self, obs_shape, heads: ActionHeads, cfg: FeatConfig, ob_std: float):
        super().__init__()
        self.dim = cfg.dim
        self.spherical = cfg.spherical
        self.encoder = _Embedding(obs_shape, cfg, out_dim=2 * cfg.dim)
        channels = obs_shape[0] if cfg.spherical else 2 * obs_shape[0]
        self.decoder = Deconvnet(cfg.dim, channels, obs_shape[1:])
        if cfg.spherical:
            self.log_scale = nn.Parameter(torch.ones(()))  # softplus(max(., -4)) is the pixel std
        self.register_buffer("ob_std", torch.tensor(float(ob_std)))  # dequantisation noise is U[0,1) / std

    def forward(self, x):
        h = self.encoder(x)
        return Encoding(h[:, : self.dim], F.softplus(h[:, self.dim :]))

    def aux_loss(self, enc, enc_next, actions, x):
        mean, scale = enc.features.float(), enc.scale.float()
        z = mean + scale * torch.randn_like(mean)
        out = self.decoder(z).float()
        c = x.shape[1]
        if self.spherical:
            loc, pix_scale = out, F.softplus(torch.clamp(self.log_scale, min=-4.0)).expand_as(out)
        else:
            loc, pix_scale = out[:, :c], F.softplus(out[:, c:])
        target = x + torch.rand_like(x) / self.ob_std
        log_lik = -0.5 * ((target - loc) / pix_scale) ** 2 - torch.log(pix_scale) - 0.5 * math.log(2 * math.pi)
        kl = 0.5 * (mean**2 + scale**2 - 1.0) - torch.log(scale)
        return -(log_lik.flatten(1).sum(1) - kl.sum(1))


class Deconvnet(nn.Module):
    """The reference's `small_deconvnet`: fc to 8x8x64, then 3 transposed convs to 96x96, cropped to 84x84.

    TF 'same' transposed convs map to PyTorch padding 1 (k4 s2) and 3 (k8 s2); the last (k8 s3) gives
    101 rows unpadded, of which TF keeps [2:98]; with the [6:-6] crop that is [8:92] (docs/authors-code.md §3.7).
    A learned positional bias, initialised to 0, is added to the output.
    """

    def __init__(self, z_dim: int, channels: int, hw: tuple[int, int]):
        super().__init__()
        self.fc = fc(z_dim, 8 * 8 * 64)
        self.deconvs = nn.ModuleList(
            [
                glorot_(nn.ConvTranspose2d(64, 128, 4, stride=2, padding=1)),
                glorot_(nn.ConvTranspose2d(128, 64, 8, stride=2, padding=3)),
                glorot_(nn.ConvTranspose2d(64, channels, 8, stride=3)),
            ]
        )
        self.pos_bias = nn.Parameter(torch.zeros(1, channels, *hw))

    def forward(self, z):
        h = leaky_relu(self.fc(z)).view(-1, 64, 8, 8)
        h = leaky_relu(self.deconvs[0](h))
        h = leaky_relu(self.deconvs[1](h))
        h = self.deconvs[2](h)[:, :, 8:92, 8:92]
        return h + self.pos_bias


class PixelFeatures(FeatureSpace):
    """Pixels: phi(x) is the normalised observation itself; no parameters (reference `JustPixels`)."""

    def __init__(self, obs_shape, heads: ActionHeads, cfg: FeatConfig):
        super().__init__()

    def forward(self, x):
        return Encoding(x)


def make_feature_space(cfg: FeatConfig, obs_shape, heads: ActionHeads, ob_std: float) -> FeatureSpace:
    if cfg.kind == Feat.rf:
        return RandomFeatures(obs_shape, heads, cfg)
    if cfg.kind == Feat.idf:
        return InverseDynamicsFeatures(obs_shape, heads, cfg)
    if cfg.kind == Feat.vae:
        return VAEFeatures(obs_shape, heads, cfg, ob_std)
    return PixelFeatures(obs_shape, heads, cfg)
