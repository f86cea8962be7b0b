"""benchmarks/roofline.py: each part's FLOPs as the layers imply, and a bound printed."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from tests.conftest import ROOT


def forward_flops(net, x) -> list[float]:
    """Each conv and dense layer's forward FLOPs per sample (2 x multiply-adds), in call order."""
    import torch

    out = []

    def hook(module, _, y):
        out.append(2 * y[0].numel() * module.weight[0].numel())  # every output value: one row of the weight

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)]
    with torch.no_grad():
        net(*x)
    for handle in handles:
        handle.remove()
    return out


@pytest.mark.slow
def test_the_roofline_counts_each_parts_flops_as_the_layers_imply():
    # Random features, T = 16 steps, 1 epoch: the rollout's policy passes (T + 1 per env: the last
    # values too), the reward pass (features of T + 1 frames, the dynamics model on T), and the epoch:
    # forward and backward of the policy and the dynamics model (3x their forward, less the input
    # gradient of each one's first layer: the frames, and features the dynamics loss never trains).
    # Were the random features recomputed in the epoch, optimisation would count their forward too.
    import torch

    from curiosity.algo.actions import ActionHeads
    from curiosity.algo.dynamics import MLPDynamics
    from curiosity.algo.networks import Policy, SmallConvNet

    spec = importlib.util.spec_from_file_location("roofline", ROOT / "benchmarks" / "roofline.py")
    roofline = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(roofline)
    steps = 16
    parts = roofline.flops_per_step("rf", "fp32", steps, epochs=1)
    frames, heads = torch.zeros(1, 4, 84, 84), ActionHeads(4)  # Breakout: 4 actions
    policy = forward_flops(Policy((4, 84, 84), 4), [frames])
    features = forward_flops(SmallConvNet((4, 84, 84), 512), [frames])
    dynamics = forward_flops(MLPDynamics(512, heads), [torch.zeros(1, 512), torch.zeros(1, dtype=torch.long)])
    assert len(policy) == 8 and len(dynamics) == 10  # 3 convs, fc, 2 hidden, 2 heads; 1 + 4 x 2 + 1 dense
    assert parts["policy"] == pytest.approx(sum(policy) * (steps + 1) / steps)
    assert parts["reward"] == pytest.approx(sum(features) * (steps + 1) / steps + sum(dynamics))
    expected = 3 * sum(policy) - policy[0] + 3 * sum(dynamics) - dynamics[0]
    assert parts["optimisation"] == pytest.approx(expected)


@pytest.mark.slow
def test_quick_roofline_prints_a_bound():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "roofline.py"), "--quick"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    row = next(line for line in out.stdout.splitlines() if line.startswith("| rf | fp32 |"))
    bound = float(row.strip("| \n").split("|")[-1])
    assert 0 < bound < 1  # a share of env-only stepping
