"""analysis/curves.py: the curves come from the run's curve artifact, cached, else its metric history."""

from __future__ import annotations

import pandas as pd
import pytest
from mlflow import MlflowClient

from analysis import tables
from analysis.load import load_study
from tests.analysis.tracked import CURVES, STEPS


@pytest.mark.xdist_group("analysis")
def test_curves_come_from_the_cache_the_second_time(study_store, tmp_path, monkeypatch):
    uri, parent = study_store
    first = load_study(parent.info.run_id, uri, tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("*.parquet"))) == len(CURVES) + 1  # each run's, and the study's

    def offline(*args, **kwargs):
        raise AssertionError("the second pass must not download curves")

    monkeypatch.setattr(MlflowClient, "download_artifacts", offline)
    monkeypatch.setattr(MlflowClient, "get_metric_history", offline)
    monkeypatch.setattr(pd, "read_csv", offline)  # a local store's curve.csv is read in place
    second = load_study(parent.info.run_id, uri, tmp_path / "cache")
    pd.testing.assert_frame_equal(
        first.curves.sort_values(["run_id", "metric", "step"]).reset_index(drop=True),
        second.curves.sort_values(["run_id", "metric", "step"]).reset_index(drop=True),
        check_dtype=False,
    )


@pytest.mark.xdist_group("analysis")
def test_metric_history_is_the_fallback(study_store, monkeypatch):
    uri, parent = study_store

    def no_artifact(*args, **kwargs):
        raise OSError("no curve artifact")

    monkeypatch.setattr(MlflowClient, "download_artifacts", no_artifact)
    monkeypatch.setattr(pd, "read_csv", no_artifact)  # nor one in place
    study = load_study(parent.info.run_id, uri)
    finals = tables.final_returns(study).set_index(["env", "method"])
    assert finals.loc[("Pong", "idf"), "mean"] == pytest.approx(7.0)
    sel = study.curves[study.curves.metric == "ext/return_mean"]
    assert sorted(sel.frames.unique()) == [4 * s for s in STEPS]  # frames = step x env.frame_skip
