"""curiosity/algo/features/base.py: what a feature space answers when the agent asks (its own loss, its
dynamics model), and the embedding's batch norm."""

from __future__ import annotations

import numpy as np
import torch

from curiosity.algo.dynamics import MLPDynamics
from tests.algo.agents import NA, OBS, make_agent


def test_a_fixed_feature_space_has_no_loss_of_its_own_and_an_mlp_predicts_it():
    agent = make_agent("rf", dim=32)
    x = torch.randn(5, *OBS)
    enc = agent.features(x)
    loss = agent.features.aux_loss(enc, enc, torch.zeros(5, dtype=torch.long), x)
    assert loss.shape == (5,) and not loss.any()
    assert isinstance(agent.dynamics, MLPDynamics)
    assert agent.dynamics(enc.features, torch.randint(0, NA, (5,))).shape == (5, 32)


def test_batchnorm_features_use_batch_statistics():
    agent = make_agent("rf", batchnorm=True)
    agent.eval()  # even in eval mode: no running statistics are kept
    phi = agent.features(torch.randn(64, *OBS)).features
    np.testing.assert_allclose(phi.mean(0).detach().numpy(), 0.0, atol=1e-4)
    assert not agent.features.reuse_features
