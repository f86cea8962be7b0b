"""curiosity/algo/dynamics.py: the forward-dynamics models' inputs and outputs."""

from __future__ import annotations

import torch
from torch import nn

from curiosity.algo.actions import ActionHeads
from curiosity.algo.dynamics import MLPDynamics, UNetDynamics
from tests.algo.agents import NA, OBS


def test_mlp_dynamics_concatenates_the_action_at_every_layer():
    dyn = MLPDynamics(512, ActionHeads(NA))
    linears = [m for m in dyn.modules() if isinstance(m, nn.Linear)]
    assert len(linears) == 10  # input, 4 blocks x 2, output
    assert all(layer.in_features == 512 + NA for layer in linears)
    assert dyn(torch.randn(3, 512), torch.tensor([0, 1, 5])).shape == (3, 512)


def test_unet_dynamics_maps_frame_stack_to_frame_stack():
    unet = UNetDynamics(OBS, ActionHeads(NA))
    assert unet(torch.randn(2, *OBS), torch.tensor([0, 3])).shape == (2, *OBS)
