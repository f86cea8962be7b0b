"""feat=pixels: the normalised observation itself."""

from __future__ import annotations

from curiosity.algo.dynamics import UNetDynamics
from curiosity.algo.features.base import Encoding, FeatureSpace


class PixelFeatures(FeatureSpace):
    """Pixels: phi(x) is the normalised observation itself; no parameters (reference `JustPixels`),
    predicted by an action-conditioned U-Net."""

    kind = "pixels"
    convs_read_obs = False  # the features are the observations: they stay float32

    def forward(self, x):
        return Encoding(x)

    def make_dynamics(self, obs_shape, heads):
        return UNetDynamics(obs_shape, heads)
