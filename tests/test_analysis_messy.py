"""The analysis on the studies real sweeps produce, written straight through MLflow's public client
(not the project's tracking code): runs recorded twice, filtered grids, and targets that are not sweeps."""

import json

import pandas as pd
import pytest
from mlflow import MlflowClient
from mlflow.entities import Metric, Param

from analysis import figures, tables
from analysis.__main__ import main as analysis_main
from analysis.load import load_study

STEPS = [100, 200, 300]


@pytest.fixture
def client(store):
    return MlflowClient(store)


def sweep_parent(client, name="grid", params=None, overrides="feat=rf"):
    exp = client.get_experiment_by_name("curiosity") or client.get_experiment(client.create_experiment("curiosity"))
    tags = {"is_sweep": "true", "sweep": name, "overrides": overrides, "sweeper_params": json.dumps(params or {})}
    return client.create_run(exp.experiment_id, run_name=name, tags=tags)


def public_run(
    client, parent, env, seed, values, feat="rf", run_key=None, status="FINISHED", agent="curiosity", steps=STEPS
):
    """One run as the trainer records it: identity tags, the flattened config, an ext/return_mean history."""
    tags = {"env": env, "feat": feat, "agent": agent, "seed": str(seed), "scale": "smoke",
            "run_key": run_key or f"{env}-{feat}-{seed}", "sweep": parent.data.tags["sweep"],
            "mlflow.parentRunId": parent.info.run_id}  # fmt: skip
    run = client.create_run(parent.info.experiment_id, run_name=f"{env}-{feat}-s{seed}", tags=tags)
    params = {"env.game": env, "feat.kind": feat, "agent.name": agent, "seed": seed, "scale.name": "smoke",
              "scale.total_steps": 300, "scale.num_envs": 1, "scale.num_steps": 100, "env.frame_skip": 4}  # fmt: skip
    metrics = [Metric(k, v, 0, s) for s, v in zip(steps, values, strict=True) for k, v in {"ext/return_mean": v,
               "perf/sps": 1.0}.items()]  # fmt: skip
    client.log_batch(run.info.run_id, metrics=metrics, params=[Param(k, str(v)) for k, v in params.items()])
    client.set_terminated(run.info.run_id, status)
    return run.info.run_id


def test_a_run_recorded_twice_counts_once_and_a_conflict_is_reported(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    first = public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    again = public_run(client, parent, "Pong", 0, [1.0, 2.0, 9.0])  # the same run_key: a re-launched cell
    public_run(client, parent, "Breakout", 0, [1.0, 1.0, 1.0])
    other = public_run(client, parent, "Breakout", 0, [5.0, 5.0, 5.0], run_key="made-by-another-version")
    study = load_study(parent.info.run_id, store)
    text = "\n".join(study.issues)
    assert (
        f"counted once: Pong/rf seed 0 has 2 finished runs of run_key Pong-rf-0; kept {first}, left out {again}" in text
    )
    assert "conflict: Breakout/rf seed 0 has 2 finished runs of one setting but different run_keys" in text
    assert f"left out {other}" in text
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 1 and finals.loc["Pong", "mean"] == pytest.approx(3.0)  # not (3 + 9) / 2
    assert finals.loc["Breakout", "seeds"] == 1 and finals.loc["Breakout", "mean"] == pytest.approx(1.0)
    assert set(study.curves.run_id) == set(study.runs.run_id)  # the left-out runs' curves are not loaded either


def test_pooling_a_sweep_with_its_own_experiment_counts_each_run_once(client, store):
    parent = sweep_parent(client)
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    study = load_study([parent.data.tags["sweep"], "curiosity"], store)
    assert len(study.finished()) == 1 and not any("counted once" in i for i in study.issues)


def test_cells_the_filter_leaves_out_are_not_missing(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout,Seaquest"})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    public_run(client, parent, "Breakout", 0, [1.0, 2.0, 3.0])
    filtered = load_study(parent.info.run_id, store, filter_string="tags.env = 'Pong'")
    assert list(filtered.finished().env) == ["Pong"]
    missing = [i for i in filtered.issues if i.startswith("missing cell")]
    assert missing == ["missing cell (no run): env.game=Seaquest feat.kind=rf"]  # really missing; Breakout is not


def test_targets_that_are_not_sweeps_get_one_line_and_a_non_zero_exit(client, store, tmp_path):
    parent = sweep_parent(client, name="grid")
    child = public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    lone = client.create_run(parent.info.experiment_id, run_name="lone").info.run_id
    empty = sweep_parent(client, name="empty")

    def cli(target):
        with pytest.raises(SystemExit) as err:
            analysis_main([target, "--out", str(tmp_path / "out"), "--tracking-uri", store, "--no-log"])
        message = str(err.value)
        assert err.value.code != 0 and "\n" not in message and "Traceback" not in message
        return message

    assert cli("0" * 32) == f"no run {'0' * 32} in {store}"
    assert cli(child) == f"run {child} is one job of sweep 'grid': analyse the sweep (python -m analysis grid)"
    assert (
        cli(lone) == f"run {lone} is a single run, not a sweep: analyse its experiment (python -m analysis curiosity)"
    )
    assert cli(empty.info.run_id) == f"empty: no runs in {store} yet"
    assert cli("empty") == f"empty: no runs in {store} yet"


def test_methods_that_share_no_grid_point_are_left_out_of_the_comparison_not_counted_as_a_loss(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    for env in ("Pong", "Breakout"):
        public_run(client, parent, env, 0, [5.0, 6.0, 7.0])
    public_run(client, parent, "Pong", 0, [1.0, 1.0, 1.0], agent="random", feat="none")
    # Breakout's random run starts after the rf run ends: no common frame, nothing to compare.
    public_run(client, parent, "Breakout", 0, [1.0, 1.0, 1.0], agent="random", feat="none", steps=[400, 500, 600])
    study = load_study(parent.info.run_id, store)
    wins = tables.win_rates(study).set_index("method")
    assert wins.loc["rf", "games"] == 1 and wins.loc["rf", "wins_most"] == 1 and wins.loc["rf", "wins_end"] == 1
    assert "Breakout: rf and random share no point of the common frame grid; left out of rf vs random" in study.issues


def test_short_and_one_point_runs_are_listed_and_left_out(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1,2")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    short = public_run(client, parent, "Pong", 1, [1.0, 50.0], steps=[100, 200])  # budget 300
    single = public_run(client, parent, "Pong", 2, [70.0], steps=[300])
    study = load_study(parent.info.run_id, store)
    assert f"short run, left out: Pong-rf-s1 ({short}) ends at step 200 of its budget 300" in study.issues
    assert f"curve of 1 point, left out: Pong-rf-s2 ({single})" in study.issues
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 1 and finals.loc["Pong", "mean"] == pytest.approx(3.0)
    grid_end = study.curves.frames.max()
    assert grid_end == 4 * 300  # the grid is not cut to the short run's 800 frames


def test_a_game_with_only_random_runs_is_never_mixed_into_normalised_scores(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    public_run(client, parent, "Pong", 0, [1.0, 1.0, 1.0], agent="random", feat="none")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 5.0])
    public_run(client, parent, "Breakout", 0, [40.0, 40.0, 40.0], agent="random", feat="none")
    study = load_study(parent.info.run_id, store)
    scores = tables.normalized_finals(study)
    assert {m: sorted(games) for m, games in scores.items()} == {"random": ["Pong"], "rf": ["Pong"]}
    assert scores["rf"]["Pong"].tolist() == [1.0] and scores["random"]["Pong"].tolist() == [0.0]
    assert "Breakout: no method beats the random agent, so no normalised score; left out of the IQM" in study.issues
    assert tables.aggregate(study, reps=50).set_index("method").loc["rf", "iqm"] == pytest.approx(1.0)


def test_figures_give_each_methods_seeds_and_write_where_the_count_changes(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    for seed in (0, 1):
        public_run(client, parent, "Pong", seed, [1.0, 2.0, 3.0])
        public_run(client, parent, "Breakout", seed, [1.0, 2.0, 3.0])
    public_run(client, parent, "Pong", 2, [2.0, 3.0], steps=[200, 300])  # starts later, ends at the budget
    public_run(client, parent, "Pong", 0, [4.0, 5.0], feat="idf", steps=[299, 300])  # on one grid point only
    fig = figures.panels(load_study(parent.info.run_id, store))
    assert sorted(t.get_text() for t in fig.legends[0].get_texts()) == ["idf (n=1)", "rf (n=2-3)"]
    axes = {ax.get_title(): ax for ax in fig.axes if ax.get_visible()}
    lines = {line.get_label(): line for line in axes["Pong"].get_lines()}
    assert lines["idf (n=1)"].get_marker() == "o" and lines["rf (n=3)"].get_marker() != "o"  # one point: a marker
    # rf starts on two seeds and the third joins at 800 frames; Breakout's two seeds span it all: nothing written.
    assert [t.get_text() for t in axes["Pong"].texts] == ["n=2", "n=3"] and not axes["Breakout"].texts


def test_titles_use_the_sweeps_names_not_their_hashes():
    from analysis.figures import display_name
    from analysis.load import Study

    def named(name):
        return display_name(Study(name, pd.DataFrame(), pd.DataFrame()))

    assert named("atari48-9c691f5ed7ae + fig2_mario-0123456789ab") == "atari48 + fig2_mario"
    assert named("config-50a1df546c1b") == "sweep" and named("curiosity") == "curiosity"


def test_the_sparse_reward_table_shows_the_papers_numbers_beside_ours(client, store, tmp_path):
    from analysis.report import build

    parent = sweep_parent(client, params={"env.game": "Venture"})
    public_run(client, parent, "Venture", 0, [0.0, 0.0, 0.0], agent="extrinsic")
    public_run(client, parent, "Venture", 0, [0.0, 100.0, 200.0], agent="ext_int")
    build(load_study(parent.info.run_id, store), tmp_path / "out", reps=20)
    page = (tmp_path / "out" / "report.md").read_text()
    assert "The paper (100 million frames, 3 seeds) beside ours (1 game, 1,200 frames per run)" in page
    assert "| Ext only (paper) | 0.00 ± 0.00 |" in page and "| Ext + Int (paper) | 416.00 ± 416.00 |" in page


def test_a_return_that_ends_in_nan_is_listed_and_left_out(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    broken = public_run(client, parent, "Pong", 1, [1.0, 90.0, float("nan")])
    study = load_study(parent.info.run_id, store)
    assert f"ext/return_mean ends in NaN, left out: Pong-rf-s1 ({broken})" in study.issues
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 1 and finals.loc["Pong", "mean"] == pytest.approx(
        3.0
    )  # not 90, its last finite
