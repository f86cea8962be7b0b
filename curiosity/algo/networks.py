"""The CNN trunk, the policy, and the initialisers, as in the authors' code (docs/authors-code.md §3).

Conventions carried over from TensorFlow: dense layers built with `fc` use normc(1.0) init (each
output unit's weight vector Gaussian, rescaled to norm 1), every other layer Glorot-uniform, biases 0;
leaky ReLU has slope 0.2 (TF's default, not PyTorch's 0.01). Tensors are NCHW, stored channels-last
for speed (see Agent); no weights are transferred from TensorFlow, so the flatten order does not matter.
"""

from __future__ import annotations

from typing import TypeVar

import torch
from torch import nn
from torch.nn import functional as F

LEAKY_SLOPE = 0.2


def leaky_relu(x: torch.Tensor) -> torch.Tensor:
    """In place, so only for a layer's fresh output: no second activation-sized buffer per layer.

    Same numbers as out of place. Autograd keeps the result for the backward pass (the slope is
    positive, so the result's sign is the input's), and none of the layers here needs its output.
    """
    return F.leaky_relu_(x, LEAKY_SLOPE)


def normc_(layer: nn.Linear, std: float = 1.0) -> nn.Linear:
    """baselines' normc_initializer: every row of the [out, in] weight is Gaussian with L2 norm `std`."""
    with torch.no_grad():
        w = torch.randn_like(layer.weight)
        layer.weight.copy_(w * std / w.norm(dim=1, keepdim=True))
        layer.bias.zero_()
    return layer


Layer = TypeVar("Layer", nn.Linear, nn.Conv2d, nn.ConvTranspose2d)


def glorot_(layer: Layer) -> Layer:
    """TF's default kernel initializer (Glorot-uniform), zero bias."""
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)  # type: ignore[arg-type]  # every layer here has one
    return layer


def fc(n_in: int, n_out: int) -> nn.Linear:
    return normc_(nn.Linear(n_in, n_out))


def layer_norm(x: torch.Tensor) -> torch.Tensor:
    """Parameter-free layer norm over the last dim with the population std (reference `layernorm`)."""
    mean = x.mean(dim=-1, keepdim=True)
    std = x.var(dim=-1, unbiased=False, keepdim=True).sqrt()
    return (x - mean) / (std + 1e-8)


class SmallConvNet(nn.Module):
    """The reference's `small_convnet`: 3 valid convs (32x8s4, 64x4s2, 64x3s1) then a linear fc to feat_dim."""

    def __init__(self, obs_shape: tuple[int, ...], feat_dim: int, last_nl=None, layernorm: bool = False):
        super().__init__()
        self.convs = nn.ModuleList(
            [
                glorot_(nn.Conv2d(obs_shape[0], 32, 8, stride=4)),
                glorot_(nn.Conv2d(32, 64, 4, stride=2)),
                glorot_(nn.Conv2d(64, 64, 3, stride=1)),
            ]
        )
        with torch.no_grad():
            n_flat = self._conv(torch.zeros(1, *obs_shape)).shape[1]
        self.fc = fc(n_flat, feat_dim)
        self.last_nl = last_nl
        self.layernorm = layernorm

    def _conv(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.convs:
            x = leaky_relu(conv(x))
        return x.flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.fc(self._conv(x))
        if self.last_nl is not None:
            x = self.last_nl(x)
        if self.layernorm:
            x = layer_norm(x)
        return x


class ObsNormalizer(nn.Module):
    """(uint8 obs - per-pixel mean) / scalar std, from a random agent, frozen for the run (docs/authors-code.md §4)."""

    mean: torch.Tensor
    std: torch.Tensor
    SLICE = 128  # observations normalised at a time into a bf16 batch: 14 MB of float32, cache-sized

    def __init__(self, obs_shape: tuple[int, ...]):
        super().__init__()
        self.register_buffer("mean", torch.zeros(obs_shape))
        self.register_buffer("std", torch.ones(()))

    def set_stats(self, mean, std: float) -> None:
        self.mean.copy_(torch.as_tensor(mean))
        self.std.fill_(std)

    def forward(self, obs: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        if obs.dim() != 4:
            return ((obs.float() - self.mean) / self.std).to(dtype)
        # One copy to float in channels-last layout (the one the convs run fastest in), normalised in place
        # against a mean in the same layout, so every pass streams through memory.
        mean = self.mean[None].contiguous(memory_format=torch.channels_last)
        if dtype == torch.float32:
            return obs.to(torch.float32, memory_format=torch.channels_last).sub_(mean).div_(self.std)
        # Computed in float32 a slice at a time and rounded once, exactly as autocast rounds a float32
        # batch at the first convolution: the same numbers, without the float32 batch in memory.
        out = torch.empty_like(obs, dtype=dtype, memory_format=torch.channels_last)
        for i in range(0, len(obs), self.SLICE):
            part = obs[i : i + self.SLICE].to(torch.float32, memory_format=torch.channels_last)
            out[i : i + self.SLICE] = part.sub_(mean).div_(self.std)
        return out


class Policy(nn.Module):
    """Policy and value on their own CNN (the reference hard-codes features_shared_with_policy=False).

    Trunk: small_convnet(leaky ReLU, 512, linear output) -> fc 512 ReLU -> fc 512 ReLU -> heads.
    Both heads use normc(1.0), not baselines' 0.01: one value head over the mixed reward.
    """

    def __init__(self, obs_shape: tuple[int, ...], num_logits: int, hidsize: int = 512):
        super().__init__()
        self.trunk = SmallConvNet(obs_shape, hidsize)
        self.hidden = nn.ModuleList([fc(hidsize, hidsize), fc(hidsize, hidsize)])
        self.logits = fc(hidsize, num_logits)
        self.value = fc(hidsize, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(x)
        for layer in self.hidden:
            h = F.relu(layer(h))
        return self.logits(h), self.value(h).squeeze(-1)
