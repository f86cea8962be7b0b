"""benchmarks/ab_update.py: every fast-path variant of the update is timed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT


@pytest.mark.slow
def test_the_interleaved_step_benchmark_prints_every_variant():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ab_update.py"), "--feats", "rf", "--precision",
                          "bf16", "--num-envs", "8", "--num-steps", "4", "--repeats", "1"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line for line in out.stdout.splitlines() if line.startswith("| rf | bf16 |")]
    assert [row.split("|")[3].strip() for row in rows] == ["before", "+ fused Adam", "+ bf16 obs"]
    assert rows[0].endswith("| 1.00x |")
