"""The run tests' fault injectors: an Atari family that turns NaN or crashes, and a tracking server that goes down."""

from __future__ import annotations

import dataclasses
import shutil
import signal

import pytest

from curiosity.envs import families
from curiosity.study.validation import validate
from tests.conftest import PLUMBING
from tests.fault_envs import FaultyAtariConfig
from tests.servers import free_port, mlflow_server


@pytest.fixture
def faulty(monkeypatch, compose_cfg):
    """faulty(**env_fields, overrides=[...]) -> a smoke config on the fault-injecting Atari family."""
    monkeypatch.setitem(families(), "faulty_atari", "tests.fault_envs")

    def make(overrides=(), **fields):
        cfg = validate(compose_cfg(["scale=smoke", "env_workers=0", "threads=1", "env.game=Pong", *overrides]))
        return dataclasses.replace(cfg, env=FaultyAtariConfig(game="Pong", **fields))

    return make


@pytest.fixture
def outage(tmp_path, monkeypatch, new_store_file):
    """A restartable `mlflow server` (same port, same store) and the args of a 16-update smoke run on it."""
    shutil.copyfile(new_store_file, tmp_path / "server.db")  # the server need not migrate a new file first
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    port, backend, artifacts = free_port(), f"sqlite:///{tmp_path / 'server.db'}", tmp_path / "artifacts"
    args = ["scale=smoke", *PLUMBING, "scale.total_steps=2048", "checkpoint_minutes=0", "progress=false",
            "tracking=server", f"tracking.uri=http://127.0.0.1:{port}",
            f"tracking.spool_dir={tmp_path / 'spool'}"]  # fmt: skip

    def server():  # killed, as a crash or a lost host ends it: no request it was serving is answered
        return mlflow_server(backend, artifacts, port, stop=signal.SIGKILL)

    return server, args, tmp_path / "spool"
