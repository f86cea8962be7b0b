"""benchmarks/numerics.py: bf16 stays numerically close to fp32, within the tolerance docs/performance.md states."""

from __future__ import annotations

import pytest

from tests.benchmarks.scripts import load_script


@pytest.mark.parametrize("feat", ["rf", "idf", "vae", "pixels"])
def test_bf16_intrinsic_rewards_and_losses_match_fp32(feat, monkeypatch):
    # The tolerance stated in docs/performance.md: every quantity within 2% (mean relative difference) and
    # intrinsic rewards correlated above 0.999 with their fp32 values. An eighth of `--numerics`'s
    # batch (8 envs x 16 steps): a CPU without bf16 kernels emulates them, slowly (docs/performance.md).
    from curiosity.envs.atari import AtariConfig

    result = load_script("numerics", monkeypatch).numerics(AtariConfig(game="Breakout"), [feat], 2, 8, 16)[feat]
    assert result["reward_corr"] > 0.999
    for key, rel in result["rel_diff"].items():
        assert rel < 0.02, (key, rel)
