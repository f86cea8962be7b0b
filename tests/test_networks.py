"""Network shapes and initialisers, and which loss trains which parameters (docs/authors-code.md §3)."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from curiosity.algo.actions import ActionHeads
from curiosity.algo.agent import Agent, split_next
from curiosity.algo.dynamics import MLPDynamics, UNetDynamics
from curiosity.algo.networks import LEAKY_SLOPE, Policy, SmallConvNet, fc, glorot_, layer_norm, leaky_relu
from curiosity.algo.ppo import ppo_update
from curiosity.algo.rollout import Rollout
from curiosity.config import AgentConfig, FeatConfig

OBS = (4, 84, 84)
NA = 6


def make_agent(kind: str, **feat) -> Agent:
    torch.manual_seed(0)
    mean = np.full(OBS, 100.0, np.float32)
    return Agent(OBS, NA, FeatConfig(kind=kind, **feat), mean, 50.0)


def fake_rollout(e=4, t=5, seed=0) -> Rollout:
    g = torch.Generator().manual_seed(seed)
    return Rollout(
        frames=torch.randint(0, 256, (e, t + OBS[0], *OBS[1:]), dtype=torch.uint8, generator=g),
        starts=torch.full((e, t + 1), -1),
        actions=torch.randint(0, NA, (e, t), generator=g),
        logp=torch.full((e, t), -math.log(NA)),
        values=torch.zeros(e, t),
        last_values=torch.zeros(e),
        ext_rewards=torch.zeros(e, t),
        dones=torch.zeros(e, t, dtype=torch.bool),
    )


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


def test_mlp_dynamics_concatenates_the_action_at_every_layer():
    dyn = MLPDynamics(512, ActionHeads(NA))
    linears = [m for m in dyn.modules() if isinstance(m, nn.Linear)]
    assert len(linears) == 10  # input, 4 blocks x 2, output
    assert all(layer.in_features == 512 + NA for layer in linears)
    assert dyn(torch.randn(3, 512), torch.tensor([0, 1, 5])).shape == (3, 512)


def test_unet_dynamics_maps_frame_stack_to_frame_stack():
    unet = UNetDynamics(OBS, ActionHeads(NA))
    assert unet(torch.randn(2, *OBS), torch.tensor([0, 3])).shape == (2, *OBS)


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


@pytest.mark.parametrize("spherical,channels", [(True, 4), (False, 8)])
def test_vae_decoder_output(spherical, channels):
    agent = make_agent("vae", spherical=spherical)
    assert agent.features.decoder(torch.randn(3, 512)).shape == (3, channels, 84, 84)
    assert agent.features.encoder.cnn.fc.out_features == 1024  # mean and scale


def test_split_next_uses_following_step_then_last_obs():
    h = torch.arange(2 * 3 + 2).float()[:, None]  # env0: 0 1 2, env1: 3 4 5, last: 6 (env0) 7 (env1)
    cur, nxt = split_next(h, 2, 3)
    assert cur.flatten().tolist() == [0, 1, 2, 3, 4, 5]
    assert nxt.flatten().tolist() == [1, 2, 6, 4, 5, 7]


def test_batchnorm_features_use_batch_statistics():
    agent = make_agent("rf", batchnorm=True)
    agent.eval()  # even in eval mode: no running statistics are kept
    phi = agent.features(torch.randn(64, *OBS)).features
    np.testing.assert_allclose(phi.mean(0).detach().numpy(), 0.0, atol=1e-4)
    assert not agent.features.reuse_features


# -- which loss trains which parameters (docs/authors-code.md §3.6) ----------------------------------------


def grads(module: nn.Module) -> list:
    return [p.grad for p in module.parameters() if p.requires_grad]


def backward_of(agent: Agent, which: str):
    agent.zero_grad(set_to_none=True)
    x = agent.obs_norm(torch.randint(0, 256, (2 * 3 + 2, *OBS), dtype=torch.uint8))
    actions = torch.randint(0, NA, (6,))
    enc, enc_next = agent.encode(x, 2, 3)
    if which == "dynamics":
        loss = agent.dynamics_error(enc.features, enc_next.features, actions).mean()
    elif which == "aux":
        loss = agent.features.aux_loss(enc, enc_next, actions, x[:6]).mean()
    else:
        logits, value = agent.policy(x[:6])
        loss = logits.sum() + value.sum()
    loss.backward()


def test_random_features_are_frozen():
    agent = make_agent("rf")
    assert all(not p.requires_grad for p in agent.features.parameters())


@pytest.mark.parametrize("kind", ["rf", "idf", "vae"])
def test_dynamics_loss_never_reaches_the_features(kind):
    agent = make_agent(kind)
    backward_of(agent, "dynamics")
    assert all(g is None for g in grads(agent.features))
    assert all(g is None for g in grads(agent.policy))
    assert all(g is not None and g.abs().sum() > 0 for g in grads(agent.dynamics))


@pytest.mark.parametrize("kind", ["idf", "vae"])
def test_feature_loss_trains_only_the_features(kind):
    agent = make_agent(kind)
    backward_of(agent, "aux")
    assert all(g is None for g in grads(agent.policy) + grads(agent.dynamics))
    assert any(g is not None and g.abs().sum() > 0 for g in grads(agent.features))


@pytest.mark.parametrize("kind", ["idf", "vae"])
def test_policy_loss_does_not_train_features_or_dynamics(kind):
    agent = make_agent(kind)
    backward_of(agent, "policy")
    assert all(g is None for g in grads(agent.features) + grads(agent.dynamics))


@pytest.mark.parametrize("kind", ["rf", "idf"])
def test_full_update_changes_exactly_the_trainable_networks(kind):
    agent = make_agent(kind)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    optimizer = torch.optim.Adam([p for p in agent.parameters() if p.requires_grad], lr=1e-3)
    rollout = fake_rollout()
    adv, ret = torch.randn(4, 5), torch.randn(4, 5)
    cached = None
    if kind == "rf":
        from curiosity.algo.reward import intrinsic_reward

        cached = intrinsic_reward(agent, rollout).features
    losses = ppo_update(
        agent,
        optimizer,
        rollout,
        adv,
        ret,
        cached,
        AgentConfig(num_minibatches=2, update_epochs=2),
        np.random.default_rng(0),
    )
    after = agent.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert any(k.startswith("policy.") for k in changed)
    assert any(k.startswith("dynamics.") for k in changed)
    feature_changed = any(k.startswith("features.") for k in changed)
    assert feature_changed == (kind == "idf")
    assert not any(k.startswith("obs_norm.") for k in changed)
    assert set(losses) >= {"policy", "value", "entropy", "aux", "dynamics", "total", "approx_kl", "clipfrac"}
    if kind == "rf":
        assert losses["aux"] == 0.0
