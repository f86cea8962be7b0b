"""The analysis package on real MLflow stores: synthetic curves of known values, logged through the
project's own tracking code, and every table number checked against hand-computed values."""

import math
import os

import numpy as np
import pandas as pd
import pytest
from mlflow import MlflowClient
from omegaconf import OmegaConf

from analysis import figures, stats, tables
from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from analysis.report import build, log_to_parents
from curiosity.config import TrackingConfig, flatten, to_plain
from curiosity.run.tracker import Tracker
from curiosity.schema import PARENT_RUN_ENV, run_key
from curiosity.study.sweep import SweepCallback
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, cli, compose_config, copy_of_new_store

pytestmark = pytest.mark.xdist_group("analysis")  # study_store is built once, on one worker

# -- the statistics, by hand -----------------------------------------------------------------------


def test_mean_and_standard_error():
    mean, se, n = stats.mean_se(np.array([[4.0, 1.0], [2.0, np.nan]]))
    assert mean.tolist() == [3.0, 1.0] and n.tolist() == [2, 1]
    assert se[0] == pytest.approx(math.sqrt(2.0) / math.sqrt(2.0))  # std(4, 2; ddof=1) / sqrt(2) = 1
    assert math.isnan(se[1])  # one seed: no band, rather than a band of zero


def test_interpolate_never_extrapolates():
    out = stats.interpolate(np.array([10.0, 20.0]), np.array([1.0, 3.0]), np.array([5.0, 10.0, 15.0, 20.0, 25.0]))
    assert np.isnan(out[0]) and np.isnan(out[4]) and out[1:4].tolist() == [1.0, 2.0, 3.0]


def test_iqm_drops_a_quarter_at_each_end():
    assert stats.iqm(np.arange(8.0)) == pytest.approx(np.mean([2, 3, 4, 5]))
    assert stats.iqm(np.array([1.0, 2.0, 3.0, 100.0])) == pytest.approx(2.5)
    assert stats.iqm(np.array([1.0, 2.0, 3.0])) == pytest.approx(2.0)  # floor(0.75) = 0 dropped: the mean


def test_stratified_bootstrap_resamples_within_games():
    point, low, high = stats.stratified_bootstrap_ci({"a": np.array([1.0, 1.0]), "b": np.array([5.0, 5.0])}, reps=200)
    assert (point, low, high) == (3.0, 3.0, 3.0)  # each game keeps its own runs: no variation possible
    point, low, high = stats.stratified_bootstrap_ci(
        {"a": np.array([0.0, 1.0]), "b": np.array([0.0, 1.0])}, np.mean, reps=4000
    )
    assert point == 0.5 and low == 0.0 and high == 1.0  # 4 draws of {0,1}: mean in {0, .25, .5, .75, 1}


def test_the_bootstrap_draws_what_a_loop_over_resamples_and_games_draws_to_the_digit():
    rng = np.random.default_rng(7)
    scores = {g: rng.normal(size=n) for g, n in zip("abcdef", [3, 1, 2, 3, 5, 3], strict=True)}
    loop = np.random.default_rng(3)  # the definition: one resample at a time, game by game
    games = list(scores.values())
    resampled = [stats.iqm(np.concatenate([g[loop.integers(0, len(g), len(g))] for g in games])) for _ in range(500)]
    want = (stats.iqm(np.concatenate(games)), *np.percentile(resampled, [2.5, 97.5]))
    got = stats.stratified_bootstrap_ci(scores, reps=500, seed=3)
    # The same draws; a row's mean may round in the last bit (numpy sums a row of a matrix in another order).
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15) and [f"{v:.6f}" for v in got] == [f"{v:.6f}" for v in want]
    assert stats.iqm(np.arange(8.0).reshape(1, 8), axis=-1).tolist() == [3.5]


def test_probability_of_improvement_counts_ties_as_half():
    x = {"a": np.array([1.0, 3.0]), "b": np.array([2.0])}
    y = {"a": np.array([2.0, 3.0]), "b": np.array([2.0])}
    # game a: pairs (1>2 no, 1>3 no, 3>2 yes, 3=3 half) = 1.5/4; game b: tie = 0.5
    assert stats.probability_of_improvement(x, y) == pytest.approx((1.5 / 4 + 0.5) / 2)


def test_normalize():
    assert stats.normalize(np.array([1.0, 3.0, 5.0]), random=1.0, best=5.0).tolist() == [0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="no 0-to-1 scale"):
        stats.normalize(np.array([1.0]), random=5.0, best=5.0)  # random is the best: undefined, not raw points


# -- synthetic studies logged through the project's tracking code ----------------------------------

STEPS = [100 * k for k in range(1, 11)]  # 10 updates; frames = 4 x steps


def ramp(start, end):
    return [start + (end - start) * i / 9 for i in range(10)]


# (game, agent, feat, seed) -> ext/return_mean curve. Random is flat; the curiosity curves are chosen
# so every comparison is clear-cut over the whole training.
CURVES = {
    ("Pong", "random", "rf", 0): [1.0] * 10,
    ("Pong", "random", "rf", 1): [1.0] * 10,
    ("Pong", "curiosity", "rf", 0): ramp(2.0, 4.0),
    ("Pong", "curiosity", "rf", 1): ramp(2.0, 2.0),
    ("Pong", "curiosity", "idf", 0): ramp(3.0, 6.0),
    ("Pong", "curiosity", "idf", 1): ramp(3.0, 8.0),
    ("Breakout", "random", "rf", 0): [5.0] * 10,
    ("Breakout", "random", "rf", 1): [5.0] * 10,
    ("Breakout", "curiosity", "rf", 0): ramp(1.0, 1.0),
    ("Breakout", "curiosity", "rf", 1): ramp(1.0, 3.0),
    ("Breakout", "curiosity", "idf", 0): ramp(0.0, 1.0),
    ("Breakout", "curiosity", "idf", 1): ramp(0.0, 0.0),
    ("Seaquest", "extrinsic", "rf", 0): ramp(0.0, 10.0),
    ("Seaquest", "extrinsic", "rf", 1): ramp(0.0, 20.0),
    ("Seaquest", "ext_int", "rf", 0): ramp(0.0, 30.0),
    ("Seaquest", "ext_int", "rf", 1): ramp(0.0, 31.0),
}


def make_parent(uri, overrides, params, tmp_path):
    config = OmegaConf.create(
        {"dry_run": False, "tracking": {"uri": uri, "experiment": "curiosity"},
         "hydra": {"overrides": {"task": overrides}, "sweeper": {"params": params},
                   "job": {"config_name": "config"}, "sweep": {"dir": str(tmp_path / "multirun")}}}
    )  # fmt: skip
    try:
        SweepCallback().on_multirun_start(config)
    finally:
        os.environ.pop(PARENT_RUN_ENV, None)  # set for the sweep's jobs; must not leak into later tests' runs
    client = MlflowClient(uri)
    [parent] = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id], "tags.is_sweep = 'true'")
    return parent


def log_run(compose_cfg, uri, game, agent, feat, seed, values, parent=None, status="FINISHED", extra=()):
    cfg = validate(
        compose_cfg([f"env.game={game}", f"agent={agent}", f"feat={feat}", f"seed={seed}", "scale=smoke", *extra])
    )
    cfg.tracking = TrackingConfig(uri=uri)
    learning = agent != "random"
    tags = {"env": game, "env_family": "atari", "feat": feat if learning else "none", "agent": agent,
            "scale": "smoke", "seed": str(seed), "git_sha": "test"}  # fmt: skip
    name = f"{game}-{feat if learning else agent}-s{seed}"
    with Tracker.open(cfg.tracking, run_key(cfg), name, tags, parent.info.run_id if parent else None) as tracker:
        tracker.log_params(flatten(to_plain(cfg)))
        rows = [{"update": i + 1, "step": s, "frames": 4 * s, "time_s": float(i), "ext/return_mean": v,
                 "ext/return_best": v + 1.0, "ext/length_mean": 10.0 * v, "perf/sps": 1.0}
                for i, (s, v) in enumerate(zip(STEPS, values, strict=True))]  # fmt: skip
        tracker.log_rows(rows)
        tracker.log_curve(rows)
        if status == "FINISHED":
            tracker.finish()
        elif status == "RUNNING":
            tracker._done = True  # leave it RUNNING, as a live run would be
    return tracker.run_id


@pytest.fixture(scope="module", autouse=True)
def _one_writer():
    """This process logs the synthetic runs one after another, alone: a new run's wait for another launch
    creating the same run at the same moment (the Tracker's LEASE_CONFIRM_S) has nobody to wait for."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("curiosity.run.tracker.LEASE_CONFIRM_S", 0.0)
        yield


@pytest.fixture(scope="module")
def study_store(tmp_path_factory, new_store_file):
    """One store for the module (building it is the slow part): the sweep parent and the CURVES runs."""
    tmp = tmp_path_factory.mktemp("study")
    store = copy_of_new_store(new_store_file, tmp)

    params = {"env.game": "Pong,Breakout,Seaquest"}
    parent = make_parent(store, ["agent=curiosity,random,extrinsic,ext_int", "feat=rf,idf", "seed=0,1"], params, tmp)
    for (game, agent, feat, seed), values in CURVES.items():
        log_run(compose_config, store, game, agent, feat, seed, values, parent)
    return store, parent


def test_runs_frame_and_curves(study_store, tmp_path):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri, tmp_path / "cache")
    assert len(study.runs) == len(CURVES) and set(study.runs.status) == {"FINISHED"}
    assert set(study.runs.method) == {"random", "rf", "idf", "extrinsic", "ext_int"}
    row = study.runs.set_index("run_name").loc["Pong-idf-s1"]
    assert (row.env, row.feat, row.agent, row.seed, row["config.feat.kind"]) == ("Pong", "idf", "curiosity", 1, "idf")
    assert row["ext/return_mean"] == pytest.approx(8.0)  # final metrics
    curve = study.curves[(study.curves.run_id == row.run_id) & (study.curves.metric == "ext/return_mean")]
    assert curve.step.tolist() == STEPS and curve.frames.tolist() == [4 * s for s in STEPS]
    assert curve.value.tolist() == pytest.approx(CURVES[("Pong", "curiosity", "idf", 1)])
    assert study.name == parent.data.tags["sweep"]
    assert load_study(parent.data.tags["sweep"], uri).runs.run_id.sort_values().tolist() == sorted(study.runs.run_id)
    assert len(load_study("curiosity", uri).runs) == len(CURVES)  # the experiment, without the parent
    # The parent's grid: 4 agents x 2 feats x 2 seeds x 3 games = 48 cells. Missing: random and
    # curiosity on Seaquest (4 + 4; random ignores feat elsewhere), extrinsic and ext_int on Pong and
    # Breakout (8 + 8) and with feat=idf on Seaquest (2 + 2).
    missing = [i for i in study.issues if i.startswith("missing cell")]
    assert len(missing) == 28
    assert "missing cell (no run): env.game=Pong agent.name=extrinsic feat.kind=rf seed=0" in missing


def test_final_returns_table(study_store):
    uri, parent = study_store
    finals = tables.final_returns(load_study(parent.info.run_id, uri)).set_index(["env", "method"])
    assert finals.loc[("Pong", "rf"), "mean"] == pytest.approx(3.0)
    assert finals.loc[("Pong", "rf"), "se"] == pytest.approx(1.0)  # finals 4 and 2
    assert finals.loc[("Pong", "idf"), ["mean", "se"]].tolist() == pytest.approx([7.0, 1.0])
    assert finals.loc[("Breakout", "rf"), ["mean", "se"]].tolist() == pytest.approx([2.0, 1.0])
    assert finals.loc[("Breakout", "idf"), ["mean", "se"]].tolist() == pytest.approx([0.5, 0.5])
    assert finals.loc[("Pong", "random"), ["mean", "se"]].tolist() == pytest.approx([1.0, 0.0])
    assert finals.loc[("Seaquest", "ext_int"), ["mean", "se"]].tolist() == pytest.approx([30.5, 0.5])
    assert (finals.seeds == 2).all()


def test_win_rates_against_random(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    wins = tables.win_rates(study).set_index("method")
    # Pong: rf (2..3) and idf (3..7) above random (1) throughout; Breakout: both below random (5) throughout.
    for method in ("rf", "idf"):
        assert wins.loc[method, ["games", "wins_most", "wins_end"]].tolist() == [2, 1, 1]
        assert wins.loc[method, "win_rate_most"] == 0.5 and wins.loc[method, "win_rate_end"] == 0.5
    detail = tables.compare(study, "rf", "random").set_index("env")
    assert detail.loc["Pong", "frac_above"] == 1.0 and detail.loc["Breakout", "frac_above"] == 0.0
    assert detail.loc["Pong", ["final_a", "final_b"]].tolist() == pytest.approx([3.0, 1.0])
    assert "extrinsic" not in wins.index  # no random agent on Seaquest


def test_idf_vs_rf_head_to_head(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    h2h = tables.head_to_head(study, "idf", "rf").iloc[0]
    # Pong: idf (3..7) above rf (2..3) throughout; Breakout: idf (0..0.5) below rf (1..2) throughout.
    assert (h2h.games, h2h.wins_most, h2h.wins_end) == (2, 1, 1)
    # P(idf > rf): Pong finals idf {6, 8} vs rf {4, 2} -> 1; Breakout idf {1, 0} vs rf {1, 3} -> (0.5)/4
    assert tables.improvement(study, "idf", "rf") == pytest.approx((1.0 + 0.5 / 4) / 2)


def test_extrinsic_vs_intrinsic_table(study_store):
    uri, parent = study_store
    ext = tables.extrinsic_vs_intrinsic(load_study(parent.info.run_id, uri)).set_index("method")
    assert ext.loc["extrinsic", ["mean", "se"]].tolist() == pytest.approx([15.0, 5.0])
    assert ext.loc["ext_int", ["mean", "se"]].tolist() == pytest.approx([30.5, 0.5])
    md = tables.by_game_md(ext.reset_index(), {"extrinsic": "Ext only", "ext_int": "Ext + Int"})
    assert "| Ext only | 15.00 ± 5.00 |" in md and "| Ext + Int | 30.50 ± 0.50 |" in md


def test_iqm_of_normalised_finals(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    scores = tables.normalized_finals(study)
    # Pong: random 1, best mean 7 (idf) -> rf finals {4, 2} -> {0.5, 1/6}.
    assert sorted(scores["rf"]["Pong"]) == pytest.approx([1 / 6, 0.5])
    assert sorted(scores["idf"]["Pong"]) == pytest.approx([5 / 6, 7 / 6])
    # Breakout: random (5) is the best method, so there is no 0-to-1 scale; Seaquest has no random run.
    # Both are left out and said so, never mixed in as raw points.
    assert "Breakout" not in scores["rf"] and "Seaquest" not in scores.get("extrinsic", {})
    assert "Breakout: no method beats the random agent, so no normalised score; left out of the IQM" in study.issues
    assert "Seaquest: no random run, so no normalised score; left out of the IQM" in study.issues
    agg = tables.aggregate(study, reps=200).set_index("method")
    assert agg.loc["rf", "games"] == 1 and agg.loc["rf", "iqm"] == pytest.approx(np.mean([1 / 6, 0.5]))
    assert agg.loc["rf", "ci_low"] <= agg.loc["rf", "iqm"] <= agg.loc["rf", "ci_high"]


def test_figures_structure(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    fig = figures.panels(study, "ext/return_mean")
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["Breakout", "Pong", "Seaquest"]
    by_title = {ax.get_title(): ax for ax in visible}
    assert len(by_title["Pong"].get_lines()) == 3  # rf, idf, random
    assert len(by_title["Pong"].collections) == 3  # one standard-error band each (2 seeds)
    assert {line.get_label().split(" ")[0] for line in by_title["Seaquest"].get_lines()} == {"extrinsic", "ext_int"}
    assert by_title["Pong"].get_xlabel() == "frames (millions)" and by_title["Pong"].get_ylabel() == "extrinsic return"
    assert by_title["Pong"].get_lines()[0].get_xdata().max() == pytest.approx(4 * 1000 / 1e6)  # frames in millions
    assert fig._suptitle.get_text().startswith("sweep: extrinsic return")  # config-<hash> reads as "sweep"
    pong_rf = next(line for line in by_title["Pong"].get_lines() if line.get_label().startswith("rf"))
    y = pong_rf.get_ydata()
    assert np.nanmax(y) == pytest.approx(3.0)  # mean of the two seeds' finals
    iqm = figures.iqm_curves(study, reps=50)
    assert len(iqm.axes) == 1 and len(iqm.axes[0].get_lines()) == 2  # rf and idf (games with a random baseline)


def test_issues_missing_failed_running_and_mixed_settings(compose_cfg, store, tmp_path):
    parent = make_parent(store, ["feat=rf", "seed=0,1,2"], {"env.game": "Pong"}, tmp_path)
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 0, ramp(1, 2), parent)
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 1, ramp(1, 3), parent, status="RUNNING")
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 3, ramp(1, 9), parent, extra=["scale.total_steps=512"])
    study = load_study(parent.info.run_id, store)
    text = "\n".join(study.issues)
    assert "missing cell (no run): env.game=Pong feat.kind=rf seed=2" in text
    assert "still running, left out: Pong-rf-s1" in text
    assert "Pong/rf: runs with different settings (scale.total_steps)" in text
    # Kept apart, never averaged, each labelled by what differs.
    assert sorted(study.finished().method) == ["rf (scale.total_steps=256)", "rf (scale.total_steps=512)"]
    finals = tables.final_returns(study).set_index("method")
    assert finals.loc["rf (scale.total_steps=256)", "seeds"] == 1
    assert finals.loc["rf (scale.total_steps=512)", "mean"] == pytest.approx(9.0)


def test_empty_study_still_reports(store, tmp_path):
    parent = make_parent(store, ["feat=rf,idf"], {"env.game": "Pong"}, tmp_path)
    study = load_study(parent.info.run_id, store)
    assert study.runs.empty and any("missing cell" in i for i in study.issues)
    paths = build(study, tmp_path / "out")
    assert (tmp_path / "out" / "report.md").exists() and paths["figures"] == []
    assert "missing cell (no run): env.game=Pong feat.kind=idf" in (tmp_path / "out" / "report.md").read_text()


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


def test_unknown_target_lists_what_exists(study_store, tmp_path):
    uri, parent = study_store
    with pytest.raises(SystemExit, match="no sweep, parent run or experiment named 'nope'") as err:
        analysis_main(["nope", "--out", str(tmp_path / "x"), "--tracking-uri", uri])
    assert parent.data.tags["sweep"] in str(err.value)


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
