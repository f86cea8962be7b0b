"""End to end: the Mario and two-player Pong sweeps run at smoke scale and their figures regenerate."""

from __future__ import annotations

import pytest
from mlflow import MlflowClient

from analysis import figures
from analysis.load import load_study
from tests.conftest import run_sweep, unnamed_metrics

# The sweep files' paper settings at smoke scale, two PPO epochs (plumbing: the figures, not the learning).
SMOKE = ["scale=smoke", "seed=0", "env.max_episode_steps=20", "progress=false", "hydra/launcher=basic",
         "agent.update_epochs=2"]  # fmt: skip


def sweep(name, *extra, cwd):
    return run_sweep(name, *SMOKE, *extra, cwd=cwd)


@pytest.mark.slow
def test_mario_and_pong_sweeps_run_and_their_figures_regenerate(tmp_path, store):
    sweep("mario_pretrain", "feat=rf", cwd=tmp_path)
    transfer = sweep("mario_transfer", "feat=rf", "env.level=1-2", cwd=tmp_path)
    study = load_study(transfer, store)
    assert sorted(study.finished().method) == ["rf", "rf from 1-1"]
    fig = figures.panels(study, "ext/return_mean")
    [ax] = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "Mario-1-2" and len(ax.get_lines()) == 2

    grid = ["scale.num_envs=4,8", "agent.num_minibatches=4", "scale.total_steps=256"]
    scaling = load_study(sweep("mario_scaling", *grid, cwd=tmp_path), store)
    assert sorted(scaling.finished().method) == ["rf (scale.num_envs=4)", "rf (scale.num_envs=8)"]
    fig = figures.panels(scaling, "ext/return_mean", x="grad_updates")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "gradient updates" and len(ax.get_lines()) == 2
    # 4 envs: 4 updates x 2 epochs x 4 minibatches; 8 envs: 2 updates of the same
    assert sorted(max(line.get_xdata()) for line in ax.get_lines()) == pytest.approx([2 * 2 * 4, 4 * 2 * 4])

    pong = load_study(sweep("pong2p", "feat=rf", cwd=tmp_path), store)
    fig = figures.panels(pong, "ext/length_mean")
    assert [a.get_title() for a in fig.axes if a.get_visible()] == ["Pong2P"]
    assert pong.finished().iloc[0]["ext/length_mean"] == pytest.approx(21.0)  # capped at 20 (+1) steps
    client = MlflowClient(store)
    runs = [
        r
        for r in client.search_runs([e.experiment_id for e in client.search_experiments()])
        if "env_family" in r.data.tags
    ]  # the trained runs, not the sweeps' parents
    assert {r.data.tags["env_family"] for r in runs} == {"mario", "pong2p"}
    assert not [unnamed_metrics(r) for r in runs if unnamed_metrics(r)]
