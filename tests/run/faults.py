"""Helpers of the fault tests: the run a store holds, its metric steps, its checkpoints, a crashed
run, a small disk. Each fault is injected for real (tests/fault_envs.py, a mounted tmpfs, a killed server)."""

from __future__ import annotations

import contextlib
import glob
import re
import subprocess
from pathlib import Path

import pytest
from mlflow import MlflowClient

from curiosity.run.trainer import train
from curiosity.schema import (
    CHECKPOINT_TAG,
)
from tests.conftest import PLUMBING


def only_run(store, experiment="curiosity"):
    client = MlflowClient(store)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs([exp.experiment_id]) if exp else []
    assert len(runs) == 1, runs
    return client, runs[0]


def steps_of(client, run_id, key="perf/sps"):
    return [m.step for m in client.get_metric_history(run_id, key)]


def update_of(tag: str) -> int:
    return int(re.search(r"checkpoint-(\d+)\.pt", tag).group(1))


def artifact_file(run, tag: str) -> Path:
    return Path(run.info.artifact_uri.removeprefix("file://")) / tag


@contextlib.contextmanager
def small_disk(path: Path, size: str):
    """A tmpfs of `size` at `path` (a real full disk: writes past it fail with ENOSPC); unmounted afterwards."""
    path.mkdir()
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if mount.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root, as in CI): {mount.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def crashed_run(faulty, tmp_path, checkpoint_minutes, seed=0):
    """A run whose env crashes in update 3 (4 envs x 32 steps); returns (its config, the crash switch)."""
    switch = tmp_path / f"crash-{seed}"
    switch.touch()
    # obs_norm_steps below crash_after: the observation statistics' env (stepped before the run exists) survives.
    cfg = faulty([*PLUMBING, "scale.total_steps=640", "scale.obs_norm_steps=30",
                  f"checkpoint_minutes={checkpoint_minutes}", f"seed={seed}"],
                 crash_after=72, crash_file=str(switch))  # fmt: skip
    with pytest.raises(RuntimeError, match="injected env crash"):
        train(cfg)
    return cfg, switch


def checkpointed_run(uri):
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name("curiosity")
    runs = client.search_runs([exp.experiment_id]) if exp else []
    return runs[0] if runs and CHECKPOINT_TAG in runs[0].data.tags else None


def log_of(tmp_path) -> str:
    logs = glob.glob(str(tmp_path / "outputs" / "*" / "run.log"))
    return Path(logs[0]).read_text() if logs else ""
