"""curiosity/algo/networks.py: the trunk, the policy, the observation normaliser and the initialisers, as in
the authors' code (docs/authors-code.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from curiosity.algo.networks import (
    LEAKY_SLOPE,
    ObsNormalizer,
    Policy,
    SmallConvNet,
    fc,
    glorot_,
    layer_norm,
    leaky_relu,
)
from tests.algo.agents import NA, OBS


def test_leaky_relu_slope_is_tf_default():
    assert LEAKY_SLOPE == 0.2
    assert leaky_relu(torch.tensor([-1.0, 2.0])).tolist() == pytest.approx([-0.2, 2.0])


def test_normc_rows_have_unit_norm_and_zero_bias():
    layer = fc(300, 50)
    np.testing.assert_allclose(layer.weight.norm(dim=1).detach().numpy(), 1.0, rtol=1e-5)
    assert torch.all(layer.bias == 0)


def test_glorot_uniform_bounds():
    conv = glorot_(nn.Conv2d(4, 32, 8, stride=4))
    fan_in, fan_out = 4 * 64, 32 * 64
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    assert conv.weight.abs().max().item() <= bound
    assert conv.weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.05)
    assert torch.all(conv.bias == 0)


def test_small_convnet_shapes_and_layer_norm():
    net = SmallConvNet(OBS, 512, layernorm=True)
    assert [c.out_channels for c in net.convs] == [32, 64, 64]
    assert net.fc.in_features == 7 * 7 * 64
    out = net(torch.randn(3, *OBS))
    assert out.shape == (3, 512)
    np.testing.assert_allclose(out.mean(-1).detach().numpy(), 0.0, atol=1e-5)
    np.testing.assert_allclose(layer_norm(out).var(-1, unbiased=False).detach().numpy(), 1.0, rtol=1e-3)


def test_policy_heads_and_normc_init():
    policy = Policy(OBS, NA)
    logits, value = policy(torch.randn(5, *OBS))
    assert logits.shape == (5, NA) and value.shape == (5,)
    for layer in [*policy.hidden, policy.logits, policy.value, policy.trunk.fc]:
        np.testing.assert_allclose(layer.weight.norm(dim=1).detach().numpy(), 1.0, rtol=1e-5)


def test_obs_normalizer_per_pixel_mean_scalar_std():
    norm = ObsNormalizer((2, 1, 1))
    norm.set_stats(np.array([[[10.0]], [[20.0]]], np.float32), 5.0)
    x = torch.tensor([[[[20]], [[20]]]], dtype=torch.uint8)
    assert norm(x).flatten().tolist() == [2.0, 0.0]
