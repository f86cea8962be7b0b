"""Shared fixtures: composing the real conf/, throw-away MLflow stores, running the CLI."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"


@pytest.fixture
def compose_cfg():
    """compose_cfg(overrides) -> the composed DictConfig, exactly as run.py would see it."""

    def _compose(overrides=()):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture(scope="session")
def new_store_file(tmp_path_factory) -> Path:
    """A SQLite file that MLflow has just initialised (its tables and migrations, the Default experiment)."""
    from mlflow import MlflowClient

    path = tmp_path_factory.mktemp("new-store") / "mlflow.db"
    MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


@pytest.fixture
def store(tmp_path, monkeypatch, new_store_file):
    """A new SQLite MLflow store; MLFLOW_TRACKING_URI points at it for this test and its subprocesses.

    A copy of one MLflow initialised once per session: initialising a file (its migrations) takes 2-4 s,
    in every test. Tests of what happens to a file that does not exist yet take `empty_store`.
    """
    shutil.copyfile(new_store_file, tmp_path / "mlflow.db")
    return _tracking_uri(tmp_path, monkeypatch)


@pytest.fixture
def empty_store(tmp_path, monkeypatch):
    """The URI of a SQLite MLflow store whose file does not exist yet, in MLFLOW_TRACKING_URI."""
    return _tracking_uri(tmp_path, monkeypatch)


def _tracking_uri(tmp_path, monkeypatch) -> str:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return uri


def cli(args, cwd, timeout=300, env=None, **popen):
    """Run `python run.py ARGS` as a user would (in os.environ, or `env`); returns CompletedProcess
    (or Popen with background=True)."""
    env = {**(os.environ if env is None else env), "MLFLOW_DISABLE_TELEMETRY": "true", "HYDRA_FULL_ERROR": "0"}
    cmd = [sys.executable, str(ROOT / "run.py"), *args, f"hydra.run.dir={cwd}/outputs/${{now:%H-%M-%S-%f}}"]
    if popen.pop("background", False):
        # Its own process group, so a test can kill it with every worker it started.
        return subprocess.Popen(
            cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def run_sweep(name, *overrides, cwd):
    """Run the sweep file sweeps/<name>.yaml with these overrides; returns the sweep's name in MLflow."""
    out = cli(["-cd", str(ROOT / "sweeps"), "-cn", name, *overrides], cwd=cwd, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return re.search(r"sweep (\S+): MLflow parent run", out.stderr + out.stdout).group(1)
