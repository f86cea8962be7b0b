"""End to end: Juggling and Ant runs and sweeps at smoke scale, into MLflow and figures."""

from __future__ import annotations

import pytest
from mlflow import MlflowClient

from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from curiosity.run.trainer import train
from curiosity.schema import run_key
from curiosity.study.configstore import paper_envs
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli, compose_config, run_sweep, unnamed_metrics

SHORT = ["scale=smoke", "env.max_episode_steps=10", "progress=false"]


@pytest.mark.slow
def test_juggling_and_ant_runs_finish_into_mlflow_with_their_metrics_and_a_video(compose_cfg, store):
    # The commands, trained in this process (the CLI and the launcher: the sweeps below,
    # tests/run/test_trainer.py).
    video = ["video.enabled=true", "video.max_steps=30", "threads=1"]
    for args in (["env=juggling", "feat=rf"], ["env=ant", "feat=idf"]):  # idf: the inverse head over 8 heads
        assert train(validate(compose_cfg([*args, *SHORT, *video]))) == "finished"
    client = MlflowClient(store)
    experiment = client.get_experiment_by_name("curiosity").experiment_id
    runs = {r.data.tags["env"]: r for r in client.search_runs([experiment])}
    assert sorted(runs) == ["Ant", "Juggling"] and all(r.info.status == "FINISHED" for r in runs.values())
    jug, walk = runs["Juggling"].data.metrics, runs["Ant"].data.metrics
    assert {"env/bounces", "env/balls_lost", "ext/rollout_reward"} <= set(jug)
    assert jug["env/bounces"] == jug["ext/return_mean"]  # the extrinsic return counts bounces
    assert {"env/distance", "env/displacement", "ext/length_mean"} <= set(walk) and walk["loss/aux"] > 0
    for run in runs.values():
        assert not unnamed_metrics(run)
        [mp4] = client.list_artifacts(run.info.run_id, "video")
        assert mp4.path == "video/agent.mp4" and mp4.file_size > 1000


def dry_run_lines(name, *overrides, cwd):
    out = cli(["-cd", str(ROOT / "sweeps"), "-cn", name, "dry_run=true", "hydra/launcher=basic", *overrides], cwd=cwd)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout, {line.split()[1]: line for line in out.stdout.splitlines() if line.startswith("dry-run ")}


@pytest.mark.slow
def test_both_sweeps_preview_and_run_at_smoke_scale_and_their_figures_regenerate(tmp_path, store):
    said, study = dry_run_lines("paper54", cwd=tmp_path)
    labels = {f"env={e}" for e in paper_envs()} - {"env=Mario"} | {"env=Mario-1-1"}  # Mario is labelled by level
    assert "sweep: 54 jobs: 54 new" in said and set(study) == labels
    assert "num_envs=32" in study["env=MazeTV"] and "num_envs=128" in study["env=Zaxxon"]
    for name in ("juggling", "ant"):
        # The family sweep's cell and the study's are one run: the same run_key.
        cell = run_key(validate(compose_config(["seed=0", "feat=rf"], sweep=name)))
        assert f"run_key={cell} " in study[f"env={name.capitalize()}"] + " "
    # The sweep files set the paper's scale, which scale=smoke does not override: each key is set here.
    smoke = [*SHORT, "seed=0", "hydra/launcher=basic", "scale.num_envs=4", "scale.num_steps=32",
             "scale.total_steps=256", "agent.num_minibatches=2", "agent.update_epochs=2"]  # fmt: skip
    for name, expected in (("juggling", {"bounces.png", "rollout_bounces.png"}), ("ant", {"distance.png"})):
        sweep = run_sweep(name, *smoke, cwd=tmp_path)
        assert sorted(load_study(sweep, store).finished().method) == ["idf", "rf"]
        report = tmp_path / name
        assert analysis_main([sweep, "--out", str(report), "--cache", str(tmp_path / "cache")]) == 0
        assert expected | {"episode_lengths.png"} <= {p.name for p in report.iterdir()}
