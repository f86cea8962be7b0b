"""analysis/report.py: every table and figure into one folder, the report page, and the parent run."""

from __future__ import annotations

import pytest
from mlflow import MlflowClient

from analysis import tables
from analysis.load import load_study
from analysis.report import build, log_to_parents
from tests.analysis.tracked import make_parent


@pytest.mark.xdist_group("analysis")
def test_empty_study_still_reports(store, tmp_path):
    parent = make_parent(store, ["feat=rf,idf"], {"env.game": "Pong"}, tmp_path)
    study = load_study(parent.info.run_id, store)
    assert study.runs.empty and any("missing cell" in i for i in study.issues)
    paths = build(study, tmp_path / "out")
    assert (tmp_path / "out" / "report.md").exists() and paths["figures"] == []
    assert "missing cell (no run): env.game=Pong feat.kind=idf" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.xdist_group("analysis")
def test_report_and_logging_to_the_parent_run(study_store, tmp_path):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    paths = build(study, tmp_path / "report", reps=100, pdf=True)
    names = {p.name for p in paths["tables"]}
    assert {"final_returns.csv", "win_rates.csv", "idf_vs_rf.csv", "extrinsic_vs_intrinsic.csv", "iqm.csv"} <= names
    assert {"returns.png", "returns.pdf", "best_returns.png", "episode_lengths.png", "iqm.png"} <= {
        p.name for p in paths["figures"]
    }
    page = (tmp_path / "report" / "report.md").read_text()
    assert "| rf | 1/2 (50%) | 1/2 (50%) |" in page and "![returns](returns.png)" in page
    # The paper beside us, each with its budget (the synthetic runs: 256 agent steps x frame skip 4).
    assert "The paper (48 Atari games, the paper's full runs) beside ours (3 games, 1,024 frames per run)" in page
    assert "| rf | 67% | 50% | 70% | 50% |" in page and "| idf | 71% | 50% | 75% | 50% |" in page
    assert "The paper: IDF better than RF on 55% of the games" in page
    assert log_to_parents(study, tmp_path / "report") == [parent.info.run_id]
    logged = {a.path for a in MlflowClient(uri).list_artifacts(parent.info.run_id, "analysis")}
    assert {"analysis/report.md", "analysis/win_rates.csv", "analysis/returns.png"} <= logged


@pytest.mark.xdist_group("analysis")
def test_the_issues_are_the_studys_then_each_tables_whichever_table_ran_before(study_store, tmp_path):
    uri, parent = study_store
    fresh = load_study(parent.info.run_id, uri)
    own = list(fresh.issues)
    first = build(fresh, tmp_path / "first", reps=20)["issues"]
    used = load_study(parent.info.run_id, uri)
    tables.normalized_finals(used)  # tables run before the report, in another order
    tables.win_rates(used)
    assert used.issues == own  # no table adds to the study's own issues
    assert build(used, tmp_path / "second", reps=20)["issues"] == first
    notes = [
        "Breakout: no method beats the random agent, so no normalised score; left out of the IQM",
        "Seaquest: no random run, so no normalised score; left out of the IQM",
    ]
    assert first == own + notes
    page = (tmp_path / "first" / "report.md").read_text()
    assert all(f"- {note}" in page for note in notes)
