"""The throughput harness never rots (--quick), and bf16 stays numerically close to fp32."""

import importlib.util
import re
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.conftest import ROOT

SCRIPT = ROOT / "benchmarks" / "throughput.py"


def load_benchmark():
    spec = importlib.util.spec_from_file_location("throughput", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("env", ["atari", "mario", "maze"])
def test_quick_benchmark_prints_a_table(env):
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--storage", "--env", env],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert {"atari": "Breakout", "mario": "Mario-1-1", "maze": "Maze"}[env] + ", 8 envs" in out.stdout
    row = next(line for line in out.stdout.splitlines() if line.startswith("| rf | fp32 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    e2e, ceiling, ratio = float(cells[2]), float(cells[3]), float(cells[4])
    assert e2e > 0 and ceiling > 0 and ratio == pytest.approx(e2e / ceiling, rel=0.05, abs=0.02)  # SPS are rounded
    assert re.search(r"Storage at 2048 envs x 128 steps: .* \(ratio 1\.0\d\d;", out.stdout)


@pytest.mark.parametrize("feat", ["rf", "idf", "vae", "pixels"])
def test_bf16_intrinsic_rewards_and_losses_match_fp32(feat):
    # The tolerance stated in the README: every quantity within 2% (mean relative difference) and
    # intrinsic rewards correlated above 0.999 with their fp32 values.
    result = load_benchmark().numerics(SimpleNamespace(threads=2, env="atari", game="Breakout", feats=[feat]))[feat]
    assert result["reward_corr"] > 0.999
    for key, rel in result["rel_diff"].items():
        assert rel < 0.02, (key, rel)


def test_unknown_env_is_refused_with_the_choices():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--env", "doom"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode != 0 and "--env 'doom': choose one of atari, mario, pong2p, maze" in out.stderr
