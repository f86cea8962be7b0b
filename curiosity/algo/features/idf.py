"""feat=idf: inverse-dynamics features."""

from __future__ import annotations

import torch
from torch import nn

from curiosity.algo.features.base import Embedding, Encoding, FeatureSpace
from curiosity.algo.networks import fc


class InverseDynamicsFeatures(FeatureSpace):
    """IDF: the CNN is trained to predict a_t from (phi(x_t), phi(x_{t+1})), and by nothing else."""

    kind = "idf"
    takes_layernorm = True

    def __init__(self, obs_shape, heads, cfg, ob_std):
        super().__init__(obs_shape, heads, cfg, ob_std)
        self.embed = Embedding(obs_shape, cfg, layernorm=cfg.layernorm)
        self.heads = heads
        self.head = nn.Sequential(fc(2 * cfg.dim, 512), nn.ReLU(), fc(512, heads.width))

    def forward(self, x):
        return Encoding(self.embed(x))

    def aux_loss(self, enc, enc_next, actions, x):
        logits = self.head(torch.cat([enc.features, enc_next.features], dim=-1))
        return self.heads.cross_entropy(logits.float(), actions)
