"""analysis/load.py: a study's runs and curves as frames, each cell counted once."""

from __future__ import annotations

import pytest
from mlflow.entities import Metric, Param

from analysis import tables
from analysis.load import load_study
from tests.analysis import tracked
from tests.analysis.public import STEPS, public_run, sweep_parent


@pytest.mark.xdist_group("analysis")
def test_runs_frame_and_curves(study_store, tmp_path):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri, tmp_path / "cache")
    assert len(study.runs) == len(tracked.CURVES) and set(study.runs.status) == {"FINISHED"}
    assert set(study.runs.method) == {"random", "rf", "idf", "extrinsic", "ext_int"}
    row = study.runs.set_index("run_name").loc["Pong-idf-s1"]
    assert (row.env, row.feat, row.agent, row.seed, row["config.feat.kind"]) == ("Pong", "idf", "curiosity", 1, "idf")
    assert row["ext/return_mean"] == pytest.approx(8.0)  # final metrics
    curve = study.curves[(study.curves.run_id == row.run_id) & (study.curves.metric == "ext/return_mean")]
    assert curve.step.tolist() == tracked.STEPS and curve.frames.tolist() == [4 * s for s in tracked.STEPS]
    assert curve.value.tolist() == pytest.approx(tracked.CURVES[("Pong", "curiosity", "idf", 1)])
    assert study.name == parent.data.tags["sweep"]
    assert load_study(parent.data.tags["sweep"], uri).runs.run_id.sort_values().tolist() == sorted(study.runs.run_id)
    assert len(load_study("curiosity", uri).runs) == len(tracked.CURVES)  # the experiment, without the parent
    # The parent's grid: 4 agents x 2 feats x 2 seeds x 3 games = 48 cells. Missing: random and
    # curiosity on Seaquest (4 + 4; random ignores feat elsewhere), extrinsic and ext_int on Pong and
    # Breakout (8 + 8) and with feat=idf on Seaquest (2 + 2).
    missing = [i for i in study.issues if i.startswith("missing cell")]
    assert len(missing) == 28
    assert "missing cell (no run): env.game=Pong agent.name=extrinsic feat.kind=rf seed=0" in missing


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
