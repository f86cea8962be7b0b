"""benchmarks/analysis_speed.py: on a tiny synthetic study, both timed passes run and print their row."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT


@pytest.mark.slow
def test_a_tiny_study_is_written_and_analysed_cold_then_warm(tmp_path):
    cmd = [sys.executable, str(ROOT / "benchmarks" / "analysis_speed.py"), "--envs", "2", "--methods", "rf,random",
           "--seeds", "1", "--points", "5", "--dir", str(tmp_path)]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "analysis of 2 envs x 2 methods x 1 seeds = 4 runs, 5 points each" in out.stdout
    assert re.search(r"^\| cold \(no curve cache\) \| \d+\.\d \| <= 20 \|$", out.stdout, re.M)
    assert re.search(r"^\| warm \(cached curves\) \| \d+\.\d \| <= 10 \|$", out.stdout, re.M)
    assert (tmp_path / "warm" / "report.md").exists()  # the CLI wrote the whole report, warm as cold
