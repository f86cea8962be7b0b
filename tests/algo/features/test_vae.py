"""curiosity/algo/features/vae.py: the decoder's output, per its likelihood."""

from __future__ import annotations

import pytest
import torch

from tests.algo.agents import make_agent


@pytest.mark.parametrize("spherical,channels", [(True, 4), (False, 8)])
def test_vae_decoder_output(spherical, channels):
    agent = make_agent("vae", spherical=spherical)
    assert agent.features.decoder(torch.randn(3, 512)).shape == (3, channels, 84, 84)
    assert agent.features.encoder.cnn.fc.out_features == 1024  # mean and scale
