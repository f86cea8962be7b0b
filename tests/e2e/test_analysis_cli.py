"""End to end: a real tiny sweep, then `python -m analysis` on it."""

from __future__ import annotations

import pandas as pd
import pytest
from mlflow import MlflowClient

from tests.conftest import PLUMBING, cli


@pytest.mark.xdist_group("analysis")
@pytest.mark.slow
def test_cli_on_a_real_tiny_sweep(tmp_path, store):
    # Short episodes (cap 10 steps) so that smoke runs finish episodes and have returns.
    grid = ["-m", "scale=smoke", *PLUMBING, "env.game=Pong,Breakout", "agent=curiosity,random", "feat=rf,idf",
            "env.max_episode_steps=10", "hydra/launcher=basic"]  # fmt: skip
    out = cli(grid, cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    client = MlflowClient(store)
    [parent] = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id], "tags.is_sweep = 'true'")
    import subprocess
    import sys

    report = tmp_path / "report"
    run = subprocess.run(
        [sys.executable, "-m", "analysis", parent.data.tags["sweep"], "--out", str(report), "--reps", "100"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    assert f"report: {report / 'report.md'}" in run.stdout and "logged to parent run" in run.stdout
    wins = pd.read_csv(report / "win_rates.csv")
    assert set(wins.method) == {"rf", "idf"} and (wins.games == 2).all()
    assert (report / "returns.png").exists() and not (report / "returns.pdf").exists()  # PDFs with --pdf
    assert "analysis/report.md" in {a.path for a in client.list_artifacts(parent.info.run_id, "analysis")}
    assert not [i for i in run.stdout.splitlines() if "missing cell" in i]  # 2 games x (rf, idf, random): all there
