"""curiosity/algo/features: every feature space's contract: shapes, layouts and precisions that change no result."""

from __future__ import annotations

import pytest
import torch

from tests.algo.agents import NA, OBS, make_agent


@pytest.mark.parametrize("kind,shape", [("rf", (512,)), ("idf", (512,)), ("vae", (512,)), ("pixels", OBS)])
def test_feature_spaces_shapes(kind, shape):
    agent = make_agent(kind)
    x = agent.obs_norm(torch.randint(0, 256, (2 * 3 + 2, *OBS), dtype=torch.uint8))
    enc, enc_next = agent.encode(x, num_envs=2, num_steps=3)
    assert enc.features.shape == (6, *shape) and enc_next.features.shape == (6, *shape)
    aux = agent.features.aux_loss(enc, enc_next, torch.zeros(6, dtype=torch.long), x[:6])
    assert aux.shape == (6,)
    assert agent.dynamics_error(enc.features, enc_next.features, torch.zeros(6, dtype=torch.long)).shape == (6,)


@pytest.mark.parametrize("kind", ["rf", "idf", "vae", "pixels"])
def test_channels_last_layout_changes_no_result(kind):
    agent = make_agent(kind)
    obs = torch.randint(0, 256, (2 * 3 + 2, *OBS), dtype=torch.uint8)
    x = agent.obs_norm(obs)
    reference = (obs.float() - agent.obs_norm.mean) / agent.obs_norm.std  # plain NCHW
    assert x.is_contiguous(memory_format=torch.channels_last) and not reference.is_contiguous(
        memory_format=torch.channels_last
    )
    assert torch.equal(x, reference)
    assert agent.policy.trunk.convs[0].weight.is_contiguous(memory_format=torch.channels_last)
    nchw = make_agent(kind).to(memory_format=torch.contiguous_format)
    assert not nchw.policy.trunk.convs[0].weight.is_contiguous(memory_format=torch.channels_last)
    actions = torch.arange(6) % NA
    for net, inp in ((agent, x), (nchw, reference)):
        enc, enc_next = net.encode(inp, 2, 3)
        net.out = (*net.policy(inp), enc.features, net.dynamics_error(enc.features, enc_next.features, actions))
    for fast, plain in zip(agent.out, nchw.out, strict=True):
        torch.testing.assert_close(fast, plain, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("kind", ["rf", "idf", "vae", "pixels"])
def test_observations_normalised_into_bf16_change_no_result(kind):
    # precision=bf16 with rf or idf normalises straight into bf16: the very numbers autocast rounds
    # the float32 batch to at the first convolution, so every output is bit-identical.
    agent = make_agent(kind)
    agent.bf16 = True
    obs = torch.randint(0, 256, (2 * 149 + 2, *OBS), dtype=torch.uint8)  # more than one slice
    x, plain = agent.normalise(obs), agent.obs_norm(obs)
    assert x.dtype == (torch.bfloat16 if kind in ("rf", "idf") else torch.float32)
    assert x.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(x, plain.to(x.dtype))
    actions = torch.arange(2 * 149) % NA
    outputs = []
    # vae and pixels get the float32 batch itself (just checked), so only rf and idf run the networks.
    for inp in (x, plain) if x.dtype == torch.bfloat16 else ():
        with agent.autocast():
            enc, enc_next = agent.encode(inp, 2, 149)
            error = agent.dynamics_error(enc.features, enc_next.features, actions)
            outputs.append((*agent.policy(inp), enc.features, error))
    for fast, reference in zip(*outputs, strict=True):
        assert torch.equal(fast, reference)
    agent.bf16 = False
    assert agent.normalise(obs).dtype == torch.float32
