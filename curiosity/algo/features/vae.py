"""feat=vae: VAE features, the posterior mean."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from curiosity.algo.features.base import Embedding, Encoding, FeatureSpace
from curiosity.algo.networks import fc, glorot_, leaky_relu


class VAEFeatures(FeatureSpace):
    """VAE: phi(x) is the posterior mean; trained by the negative ELBO on x_t (reference `VAE`).

    Spherical (the default, 'vaesph'): one learned pixel scale shared by all pixels; otherwise the
    decoder outputs a per-pixel scale too. The target is dequantised: (obs + U[0,1) - mean) / std.
    """

    kind = "vae"
    convs_read_obs = False  # the reconstruction target is the observation itself: it stays float32

    def __init__(self, obs_shape, heads, cfg, ob_std):
        super().__init__(obs_shape, heads, cfg, ob_std)
        self.spherical = cfg.spherical
        self.encoder = Embedding(obs_shape, cfg, out_dim=2 * cfg.dim)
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
