"""End to end: maze runs with and without the TV, and their sweeps, into MLflow and figures."""

from __future__ import annotations

import pytest
from mlflow import MlflowClient

from analysis import figures
from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import run_sweep, unnamed_metrics

SMOKE = ["scale=smoke", "seed=0", "env.max_episode_steps=40", "progress=false", "hydra/launcher=basic",
         "scale.num_envs=4", "scale.num_steps=32", "scale.total_steps=256", "agent.num_minibatches=2",
         "agent.update_epochs=1"]  # fmt: skip


def sweep(name, *extra, cwd):
    return run_sweep(name, *SMOKE, *extra, cwd=cwd)


@pytest.mark.slow
def test_maze_runs_with_and_without_the_tv_finish_into_mlflow_with_the_maze_metrics(compose_cfg, store):
    # The issue's commands, trained in this process (the CLI and the launcher: the sweeps below,
    # tests/run/test_trainer.py).
    for extra in ([], ["env.tv=true", "video.enabled=true", "video.max_steps=30"]):
        args = ["env=maze", "agent=ext_int", "feat=rf", "scale=smoke", "env.max_episode_steps=30", "threads=1", *extra]
        assert train(validate(compose_cfg(args))) == "finished"
    client = MlflowClient(store)
    runs = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    by_env = {r.data.tags["env"]: r for r in runs}
    assert sorted(by_env) == ["Maze", "MazeTV"] and all(r.info.status == "FINISHED" for r in runs)
    assert not [unnamed_metrics(r) for r in runs if unnamed_metrics(r)]
    tv = by_env["MazeTV"].data.metrics
    assert tv["env/success"] == 0.0 and tv["env/rooms_per_episode"] >= 1 and tv["env/tv_presses"] > 0
    assert "env/tv_presses" not in by_env["Maze"].data.metrics
    assert any(a.path == "video/agent.mp4" for a in client.list_artifacts(by_env["MazeTV"].info.run_id, "video"))


@pytest.mark.slow
def test_the_maze_and_noisy_tv_sweeps_run_at_smoke_scale_and_their_figures_regenerate(tmp_path, store):
    study = load_study(sweep("maze", "agent=extrinsic,ext_int", "feat=rf", cwd=tmp_path), store)
    assert sorted(study.finished().method) == ["ext_int", "extrinsic"]
    fig = figures.panels(study, "ext/return_mean")
    [ax] = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "Maze" and len(ax.get_lines()) == 2
    assert figures.panels(study, "env/success") is not None

    name = sweep("noisy_tv", "feat=rf", cwd=tmp_path)
    tv = load_study(name, store)
    # The TV-off cell is the maze sweep's ext_int/rf run: found finished, not trained again, counted here too.
    assert sorted(tv.finished().env) == ["Maze", "MazeTV"] and not [i for i in tv.issues if "missing" in i]
    assert tv.finished().set_index("env").loc["Maze", "run_id"] in set(study.finished().run_id)
    fig = figures.panels(tv, "env/tv_presses")
    assert [a.get_title() for a in fig.axes if a.get_visible()] == ["MazeTV"]
    assert analysis_main([name, "--out", str(tmp_path / "report"), "--cache", str(tmp_path / "cache")]) == 0
    made = {p.name for p in (tmp_path / "report").iterdir()}
    assert {"returns.png", "success.png", "maze_rooms.png", "tv_presses.png"} <= made
