"""benchmarks/analysis_speed.py: on a tiny synthetic study, the timed passes run and print their rows,
alone and among copies of it in one store."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from mlflow import MlflowClient

from analysis.load import resolve_target
from curiosity.schema import PARENT_TAG, RUN_KEY_TAG
from tests.conftest import ROOT


@pytest.mark.slow
def test_a_tiny_study_is_analysed_cold_then_warm_alone_and_among_copies_of_itself(tmp_path):
    cmd = [sys.executable, str(ROOT / "benchmarks" / "analysis_speed.py"), "--envs", "2", "--methods", "rf,random",
           "--seeds", "1", "--points", "5", "--dir", str(tmp_path), "--sweeps", "3"]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "analysis of 2 envs x 2 methods x 1 seeds = 4 runs, 5 points each" in out.stdout
    assert re.search(r"^\| cold \(no curve cache\) \| \d+\.\d \| <= 20 \|$", out.stdout, re.M)
    assert re.search(r"^\| warm \(cached curves\) \| \d+\.\d \| <= 10 \|$", out.stdout, re.M)
    assert (tmp_path / "warm" / "report.md").exists()  # the CLI wrote the whole report, warm as cold
    assert re.search(r"^\| --status \| \d+\.\d \| \|$", out.stdout, re.M)
    assert "the same sweep among 3 in one store (15 runs)" in out.stdout
    for name in ("cold \\(no curve cache\\)", "warm \\(cached curves\\)", "--status"):
        assert re.search(rf"^\| {name} \| \d+\.\d \| \d+\.\d \| \d+\.\d\d \| <= 1.5 \|$", out.stdout, re.M), name
    assert (tmp_path / "many" / "warm" / "report.md").exists()
    client = MlflowClient(f"sqlite:///{tmp_path / 'many.db'}")
    sweeps = {name: resolve_target(client, name) for name in ("speed", "speed-01", "speed-02")}
    ids = {run.info.run_id for runs, _, _ in sweeps.values() for run in runs}
    assert len(ids) == 3 * 4  # each sweep its own 4 runs, under their own ids
    for name, (runs, _, parent) in sweeps.items():
        assert len(runs) == 4 and {run.data.tags[PARENT_TAG] for run in runs} == {parent.info.run_id}, name
        assert all(run.data.tags[RUN_KEY_TAG].endswith(name[5:]) for run in runs), name
