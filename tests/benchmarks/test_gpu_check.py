"""benchmarks/gpu_check.py: runs on a CPU too, and its lockstep check catches a learner that differs."""

from __future__ import annotations

import re
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.benchmarks.scripts import load_script
from tests.conftest import ROOT

GPU_CHECK = ROOT / "benchmarks" / "gpu_check.py"


@pytest.mark.slow
def test_gpu_check_quick_runs_on_cpu_and_writes_one_results_file(tmp_path):
    # What `bash benchmarks/gpu_check.sh --quick` runs once install.sh (done: this suite runs in its venv) is through.
    assert 'python benchmarks/gpu_check.py --out "$out" "$@"' in (ROOT / "benchmarks" / "gpu_check.sh").read_text()
    out_file = tmp_path / "gpu.md"
    out = subprocess.run([sys.executable, str(GPU_CHECK), "--out", str(out_file), "--quick"],
                         capture_output=True, text=True, timeout=280)  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out_file.read_text()
    assert "(--quick: CPU, tiny settings)" in text and "**PASS**" in text
    lockstep = [line for line in text.splitlines() if re.match(r"\| (rf|idf) \| (fp32|bf16) \| \d \|", line)]
    assert len(lockstep) == 4  # rf x fp32, bf16 x 2 updates (the full check adds idf)
    rows = [line for line in text.splitlines() if re.match(r"\| [12] \| rf \| fp32 \|", line)]
    assert [row.split("|")[1].strip() for row in rows] == ["1", "2"]  # env_groups 1 and 2
    assert "of env-only" in text


def test_gpu_check_lockstep_catches_a_learner_that_differs(monkeypatch):
    # The comparison can fail: the second learner's weights start 5 % off (as a broken device kernel
    # would leave them after an update), and the check must see it.
    module = load_script("gpu_check", monkeypatch)
    import copy

    import torch

    def perturbed(agent):
        twin = copy.deepcopy(agent)
        with torch.no_grad():
            for p in twin.parameters():
                p.mul_(1.05)
        return twin

    args = SimpleNamespace(env="atari", game="Breakout", level="1-1", device="cpu", threads=2, workers=0, tf32=False,
                           num_envs=4, num_steps=16, epochs=1, minibatches=2, updates=1)  # fmt: skip
    assert module.lockstep(args, "rf", "fp32")["worst"] == 0.0
    monkeypatch.setattr(module, "deepcopy", perturbed)
    assert module.lockstep(args, "rf", "fp32")["worst"] > module.TOLERANCE
