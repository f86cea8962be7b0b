"""Synthetic studies logged through the project's own tracking code (curiosity/run/tracker.py):
curves of known values, so that every table number can be checked against a hand computation."""

from __future__ import annotations

import os

from mlflow import MlflowClient
from omegaconf import OmegaConf

from curiosity.config import TrackingConfig, flatten, to_plain
from curiosity.run.tracker import Tracker
from curiosity.schema import PARENT_RUN_ENV, run_key
from curiosity.study.sweep import SweepCallback
from curiosity.study.validation import validate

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
