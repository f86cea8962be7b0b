"""benchmarks/dry_run.py: a small grid's dry run is timed both ways and printed as a row."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT


@pytest.mark.slow
def test_the_quick_grid_is_timed_through_the_preview_and_through_hydras_path():
    cmd = [sys.executable, str(ROOT / "benchmarks" / "dry_run.py"), "--quick", "--hydra", "--repeat", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert re.search(r"^\| 4 jobs \| 4 \| \d+\.\d \| <= 5 \| \d+\.\d \|$", out.stdout, re.M), out.stdout
