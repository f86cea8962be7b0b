"""curiosity/algo/features/pixels.py: the features are the normalised observation itself, predicted by a U-Net."""

from __future__ import annotations

import torch

from curiosity.algo.dynamics import UNetDynamics
from tests.algo.agents import OBS, make_agent


def test_the_features_are_the_observation_and_a_unet_predicts_them():
    agent = make_agent("pixels")
    x = torch.randn(3, *OBS)
    assert agent.features(x).features is x
    assert not list(agent.features.parameters())  # nothing to train
    assert isinstance(agent.dynamics, UNetDynamics)
    assert not agent.features.convs_read_obs  # its targets are the observations: they stay float32
