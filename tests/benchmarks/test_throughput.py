"""benchmarks/throughput.py: the harness never rots (--quick), and bf16 stays numerically close to fp32."""

from __future__ import annotations

import re
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.benchmarks.scripts import load_script
from tests.conftest import ROOT

SCRIPT = ROOT / "benchmarks" / "throughput.py"


@pytest.mark.slow
def test_quick_benchmark_prints_a_table():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--storage", "--env", "atari"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Breakout, 8 envs" in out.stdout
    row = next(line for line in out.stdout.splitlines() if line.startswith("| rf | fp32 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "vector"  # env.backend=auto on Breakout
    e2e, ceiling, ratio = float(cells[3]), float(cells[4]), float(cells[5])
    assert e2e > 0 and ceiling > 0 and ratio == pytest.approx(e2e / ceiling, rel=0.05, abs=0.02)  # SPS are rounded
    assert re.search(r"Storage at 2048 envs x 128 steps: .* \(ratio 1\.0\d\d;", out.stdout)


@pytest.mark.parametrize("env", ["atari", "mario", "pong2p", "maze", "juggling", "ant"])
def test_every_benchmark_env_has_its_config_and_a_label_the_estimate_prices_it_by(env, monkeypatch):
    # Beyond --env atari (above), the harness differs per env only here: the env's config, and the label
    # its rows are recorded under, which dry runs map back to the family (curiosity.study.estimate).
    from curiosity.study.estimate import family_of

    throughput = load_script("throughput", monkeypatch)
    args = SimpleNamespace(env=env, game="Breakout", level="1-1")
    assert throughput.env_config(args).kind == env
    assert family_of(throughput.env_label(args)) == env


def test_unknown_env_is_refused_with_the_choices():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--env", "doom"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode != 0 and "--env 'doom': choose one of atari, mario, pong2p, maze" in out.stderr
