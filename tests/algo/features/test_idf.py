"""curiosity/algo/features/idf.py: the inverse model's loss is the cross-entropy of the action taken,
predicted from the features of the observation before it and the one after."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from tests.algo.agents import NA, OBS, make_agent


def test_the_loss_is_the_cross_entropy_of_the_action_from_both_features_in_order():
    agent = make_agent("idf", dim=16)
    x, x_next = torch.randn(6, *OBS), torch.randn(6, *OBS)
    enc, enc_next = agent.features(x), agent.features(x_next)
    actions = torch.arange(6) % NA
    loss = agent.features.aux_loss(enc, enc_next, actions, x)
    logits = agent.features.head(torch.cat([enc.features, enc_next.features], dim=-1))
    torch.testing.assert_close(loss, F.cross_entropy(logits, actions, reduction="none"))
    swapped = agent.features.aux_loss(enc_next, enc, actions, x)
    assert not torch.allclose(loss, swapped)  # (phi_t, phi_t+1) in that order: time has a direction
    assert not agent.features.reuse_features  # trained every epoch: its features change
