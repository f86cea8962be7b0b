"""curiosity/study/grid.py: a sweep's identity ignores how it is launched, and its description counts its jobs."""

from __future__ import annotations

from omegaconf import OmegaConf

from curiosity.study.grid import describe_sweep, sweep_key


def sweep(*task: str, params=None, name="config"):
    return OmegaConf.create({"hydra": {"overrides": {"task": list(task)}, "sweeper": {"params": params},
                                       "job": {"config_name": name}}})  # fmt: skip


def test_a_sweep_is_the_same_sweep_on_any_device_store_or_thread_count():
    key = sweep_key(sweep("feat=rf,idf", "seed=0,1", params={"env.game": "Pong,Breakout"}))
    # (Hydra keeps hydra/launcher=... apart, in hydra.overrides.hydra: never in the task's overrides.)
    relaunched = ("seed=0,1", "feat=rf,idf", "device=cuda", "threads=4", "dry_run=true", "tracking.uri=http://h:5000")
    assert key == sweep_key(sweep(*relaunched, params={"env.game": "Pong,Breakout"}))
    assert key != sweep_key(sweep("feat=rf,idf", "seed=0,1,2", params={"env.game": "Pong,Breakout"}))
    assert key != sweep_key(sweep("feat=rf,idf", "seed=0,1", params={"env.game": "Pong"}))
    assert key != sweep_key(sweep("feat=rf,idf", "seed=0,1", params={"env.game": "Pong,Breakout"}, name="paper54"))


def test_the_description_lists_the_grid_and_counts_its_jobs():
    text = describe_sweep(sweep("feat=rf,idf", "seed=0,1,2", "scale=smoke", params={"env.game": "Pong, Breakout"}))
    assert "`python run.py -m feat=rf,idf seed=0,1,2 scale=smoke`" in text
    assert "- **env.game**: Pong, Breakout" in text and "- **feat**: rf, idf" in text and "- **seed**: 0, 1, 2" in text
    assert "- **scale**" not in text  # one value: not a dimension of the grid
    assert "12 jobs." in text
