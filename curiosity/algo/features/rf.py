"""feat=rf: random features."""

from __future__ import annotations

from curiosity.algo.features.base import Embedding, Encoding, FeatureSpace


class RandomFeatures(FeatureSpace):
    """RF: a randomly initialised CNN, never trained (reference `feat_learning=none`)."""

    kind = "rf"
    takes_layernorm = True

    def __init__(self, obs_shape, heads, cfg, ob_std):
        super().__init__(obs_shape, heads, cfg, ob_std)
        self.embed = Embedding(obs_shape, cfg, layernorm=cfg.layernorm)
        self.embed.requires_grad_(False)
        # Batch norm makes phi depend on the batch it is computed in, so reused features would differ.
        self.reuse_features = not cfg.batchnorm

    def forward(self, x):
        return Encoding(self.embed(x))
