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
    client,
    parent,
    env,
    seed,
    values,
    feat="rf",
    run_key=None,
    status="FINISHED",
    agent="curiosity",
    steps=STEPS,
    budget=300,
    config=None,
    metric="ext/return_mean",
):
    """One run as the trainer records it: identity tags, the flattened config, an ext/return_mean history."""
    tags = {"env": env, "feat": feat, "agent": agent, "seed": str(seed), "scale": "smoke",
            "run_key": run_key or f"{env}-{feat}-{seed}", "sweep": parent.data.tags["sweep"],
            "mlflow.parentRunId": parent.info.run_id}  # fmt: skip
    run = client.create_run(parent.info.experiment_id, run_name=f"{env}-{feat}-s{seed}", tags=tags)
    params = {"env.game": env, "feat.kind": feat, "agent.name": agent, "seed": seed, "scale.name": "smoke",
              "scale.total_steps": budget, "scale.num_envs": 1, "scale.num_steps": 100,
              "env.frame_skip": 4, **(config or {})}  # fmt: skip
    metrics = [Metric(k, v, 0, s) for s, v in zip(steps, values, strict=True) for k, v in {"perf/sps": 1.0,
               metric: v}.items()]  # fmt: skip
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


def test_a_short_earlier_copy_of_a_cell_never_displaces_its_complete_run(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1")
    public_run(client, parent, "Pong", 0, [400.0, 410.0, 420.0])
    short = public_run(client, parent, "Pong", 1, [300.0, 370.0], steps=[100, 200])  # budget 300: broken
    complete = public_run(client, parent, "Pong", 1, [300.0, 350.0, 380.0])  # the same cell, re-launched
    study = load_study(parent.info.run_id, store)
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 2  # the complete copy counts; the short one is not its duplicate
    assert (finals.loc["Pong", "mean"], finals.loc["Pong", "se"]) == pytest.approx((400.0, 20.0))
    assert complete in set(study.runs.run_id) and short not in set(study.runs.run_id)
    assert [i for i in study.issues if short in i] == [
        f"short run, left out: Pong-rf-s1 ({short}) ends at step 200 of its budget 300"
    ]  # one reason, and no 'counted once': what is left of the cell is one run
    assert not [i for i in study.issues if "counted once" in i]


def test_copies_that_started_at_the_same_moment_keep_the_one_that_ended_first_and_say_so(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"})
    ids = []
    for values, end in (([1.0, 2.0, 9.0], 2_000_000), ([1.0, 2.0, 3.0], 1_000_000)):  # the second ends first
        tags = {"env": "Pong", "feat": "rf", "agent": "curiosity", "seed": "0", "scale": "smoke", "run_key": "same",
                "sweep": "grid", "mlflow.parentRunId": parent.info.run_id}  # fmt: skip
        run = client.create_run(parent.info.experiment_id, run_name="Pong-rf-s0", start_time=500_000, tags=tags)
        steps = [Metric("ext/return_mean", v, 0, s) for s, v in zip(STEPS, values, strict=True)]
        params = [Param("scale.total_steps", "300"), Param("env.game", "Pong"), Param("feat.kind", "rf")]
        client.log_batch(run.info.run_id, metrics=steps, params=params)
        client.set_terminated(run.info.run_id, "FINISHED", end_time=end)
        ids.append(run.info.run_id)
    study = load_study(parent.info.run_id, store)
    assert (
        f"counted once: Pong/rf seed 0 has 2 finished runs of run_key same; kept {ids[1]} (started at the same "
        f"moment as another: the one that ended first), left out {ids[0]}" in study.issues
    )
    assert tables.final_returns(study).set_index("env").loc["Pong", "mean"] == pytest.approx(3.0)


def test_a_return_that_ends_in_nan_has_that_one_reason_and_is_not_called_silent(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1")
    steps = [100 * k for k in range(1, 21)]
    public_run(client, parent, "Pong", 0, [float(k) for k in range(20)], steps=steps)
    broken = public_run(client, parent, "Pong", 1, [float(k) for k in range(19)] + [float("nan")], steps=steps)
    study = load_study(parent.info.run_id, store)
    assert [i for i in study.issues if "Pong-rf-s1" in i] == [
        f"ext/return_mean ends in NaN, left out: Pong-rf-s1 ({broken})"
    ]
    assert not [i for i in study.issues if i.startswith("no episode finished")]


def test_a_running_run_whose_lease_is_dead_is_called_stale_and_a_live_one_still_running(client, store):
    import socket
    import subprocess
    import sys
    import time

    parent = sweep_parent(client, params={"env.game": "Pong,Breakout,Seaquest"})
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leases = {
        "Pong": ("node-7:4242:abcd1234", time.time() - 86_400),  # expired a day ago, on another node
        "Breakout": (f"{socket.gethostname()}:{dead.pid}:abcd1234", time.time() + 60),  # its process is gone
        "Seaquest": ("node-7:4243:abcd1234", time.time() + 60),  # renewed: still training
    }
    ids = {}
    for env, (holder, expires) in leases.items():
        ids[env] = public_run(client, parent, env, 0, [1.0, 2.0], steps=[100, 200], status="RUNNING")
        client.set_tag(ids[env], "lease", holder)
        client.set_tag(ids[env], "lease_expires", f"{expires:.3f}")
    study = load_study(parent.info.run_id, store)
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(leases["Pong"][1]))
    assert (
        f"stale (lease expired {when}): probably dead; re-launch the sweep to resume it; left out: "
        f"Pong-rf-s0 ({ids['Pong']})" in study.issues
    )
    assert (
        f"stale (its trainer, pid {dead.pid} on this host, is gone): probably dead; re-launch the sweep to resume "
        f"it; left out: Breakout-rf-s0 ({ids['Breakout']})" in study.issues
    )
    assert f"still running, left out: Seaquest-rf-s0 ({ids['Seaquest']})" in study.issues
    assert not [i for i in study.issues if "still running" in i and ("Pong" in i or "Breakout" in i)]


def test_methods_with_different_budgets_are_compared_at_the_shorter_one(client, store, tmp_path):
    from analysis.report import build

    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf,idf seed=0 agent=curiosity,random")
    steps = [10_000, 20_000, 30_000, 40_000]  # rf and idf: 160 k frames; random: 80 k
    rf = public_run(client, parent, "Pong", 0, [50.0, 90.0, 110.0, 130.0], steps=steps, budget=40_000)
    public_run(client, parent, "Pong", 0, [40.0, 95.0, 120.0, 150.0], feat="idf", steps=steps[:2] + [25_000, 30_000],
               budget=30_000)  # fmt: skip
    public_run(client, parent, "Pong", 0, [100.0, 100.0], agent="random", feat="none", steps=steps[:2], budget=20_000)
    study = load_study(parent.info.run_id, store)
    # rf's end (130 at 160 k frames) against random's (100 at 80 k) would be a win; at 80 k it has 90: a loss.
    detail = tables.compare(study, "rf", tables.RANDOM).set_index("env")
    assert (detail.loc["Pong", "final_a"], detail.loc["Pong", "final_b"], detail.loc["Pong", "frames"]) == (
        90.0, 100.0, 80_000
    )  # fmt: skip
    wins = tables.win_rates(study).set_index("method")
    assert (wins.loc["rf", "games"], wins.loc["rf", "wins_end"]) == (1, 0)
    assert tables.normalized_finals(study) == {}  # at 80 k frames random (100) is the best: no 0-to-1 scale
    assert "Pong: no method beats the random agent, so no normalised score; left out of the IQM" in study.issues
    # idf (to 120 k frames) against rf (to 160 k): both at 120 k, where idf has 150 and rf 110.
    h2h = tables.compare(study, "idf", "rf").set_index("env").loc["Pong"]
    assert (h2h.final_a, h2h.final_b, h2h.frames) == (150.0, 110.0, 120_000)
    assert tables.improvement(study, "idf", "rf") == 1.0
    assert tables.final_returns(study).set_index("method").loc["rf", "mean"] == 130.0  # its own end, not compared
    assert rf in set(study.runs.run_id)
    assert (
        "Pong: budgets differ between methods (idf: 30000, random: 20000, rf: 40000 agent steps): every "
        "comparison takes each method at the shortest, 80,000 frames" in study.issues
    )
    build(study, tmp_path / "out", reps=20)
    page = (tmp_path / "out" / "report.md").read_text()
    assert page.count(tables.EQUAL_FRAMES) == 3  # above the win rates, the IQM and IDF vs RF
