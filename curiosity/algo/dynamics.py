"""Forward-dynamics models f(phi(x_t), a_t) -> phi(x_{t+1}) (docs/authors-code.md §3.4, §3.5).

The action is one-hot (one per head, side by side: curiosity/algo/actions.py) and concatenated to the
input of every layer. The prediction error, averaged
over feature dims, is both the intrinsic reward and the dynamics loss.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn
from torch.nn import functional as F

from curiosity.algo.actions import ActionHeads
from curiosity.algo.networks import fc, glorot_, leaky_relu


def prediction_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-sample mean squared error over every feature dim (mean, not sum: docs/authors-code.md §9.5), in float32."""
    return (pred.float() - target.float()).pow(2).flatten(1).mean(1)


def _cond(x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Append the one-hot action: as features to a vector, as constant channels to an image."""
    if x.dim() == 2:
        return torch.cat([x, a], dim=1)
    return torch.cat([x, a[:, :, None, None].expand(-1, -1, *x.shape[2:])], dim=1)


class MLPDynamics(nn.Module):
    """Dense to 512, 4 residual blocks of two dense layers, dense to feat_dim; Glorot init (tf.layers.dense)."""

    def __init__(self, feat_dim: int, heads: ActionHeads, hidsize: int = 512, num_blocks: int = 4):
        super().__init__()
        self.heads = heads
        na = heads.width
        self.first = glorot_(nn.Linear(feat_dim + na, hidsize))
        self.blocks = nn.ModuleList(
            nn.ModuleList([glorot_(nn.Linear(hidsize + na, hidsize)), glorot_(nn.Linear(hidsize + na, hidsize))])
            for _ in range(num_blocks)
        )
        self.out = glorot_(nn.Linear(hidsize + na, feat_dim))

    def forward(self, phi: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        a = self.heads.one_hot(actions, phi.dtype)
        h = leaky_relu(self.first(_cond(phi, a)))
        for block in self.blocks:
            dense1, dense2 = cast(nn.ModuleList, block)
            r = leaky_relu(dense1(_cond(h, a)))
            h = h + dense2(_cond(r, a))  # no activation after the sum
        return self.out(_cond(h, a))


class UNetDynamics(nn.Module):
    """Action-conditioned U-Net predicting the next normalised frame stack (used with feat=pixels).

    96x96 (84 padded by 6) -> 32 -> 16 -> 8 -> fc 512, 4 residual dense blocks, fc 4096 -> 8 -> 16 -> 32 -> 96,
    with additive skips, cropped back to 84x84. Paddings reproduce TF 'same' (docs/authors-code.md §3.7).
    """

    def __init__(self, obs_shape: tuple[int, ...], heads: ActionHeads, hidsize: int = 512, num_blocks: int = 4):
        super().__init__()
        c, na = obs_shape[0], heads.width
        self.heads = heads
        self.down = nn.ModuleList(
            [
                glorot_(nn.Conv2d(c + na, 32, 8, stride=3)),  # input padded (2, 3) by hand: TF 'same'
                glorot_(nn.Conv2d(32 + na, 64, 8, stride=2, padding=3)),
                glorot_(nn.Conv2d(64 + na, 64, 4, stride=2, padding=1)),
            ]
        )
        self.fc_in = fc(64 * 8 * 8 + na, hidsize)
        self.blocks = nn.ModuleList(
            nn.ModuleList([glorot_(nn.Linear(hidsize + na, hidsize)), glorot_(nn.Linear(hidsize + na, hidsize))])
            for _ in range(num_blocks)
        )
        self.fc_out = fc(hidsize + na, 64 * 8 * 8)
        self.up = nn.ModuleList(
            [
                glorot_(nn.ConvTranspose2d(64 + na, 64, 4, stride=2, padding=1)),
                glorot_(nn.ConvTranspose2d(64 + na, 32, 8, stride=2, padding=3)),
                glorot_(nn.ConvTranspose2d(32 + na, c, 8, stride=3)),
            ]
        )

    def forward(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        a = self.heads.one_hot(actions, x.dtype)
        h = F.pad(x, (6, 6, 6, 6))
        s1 = leaky_relu(self.down[0](F.pad(_cond(h, a), (2, 3, 2, 3))))
        s2 = leaky_relu(self.down[1](_cond(s1, a)))
        s3 = leaky_relu(self.down[2](_cond(s2, a)))
        h = leaky_relu(self.fc_in(_cond(s3.flatten(1), a)))
        for block in self.blocks:
            dense1, dense2 = cast(nn.ModuleList, block)
            r = leaky_relu(dense1(_cond(h, a)))
            h = h + dense2(_cond(r, a))
        h = leaky_relu(self.fc_out(_cond(h, a))).view(-1, 64, 8, 8) + s3
        h = leaky_relu(self.up[0](_cond(h, a))) + s2
        h = leaky_relu(self.up[1](_cond(h, a))) + s1
        return self.up[2](_cond(h, a))[:, :, 8:92, 8:92]
