"""The suite's `cli()` forks its runs from a zygote (tests/zygote.py): each must end as the same command
in a fresh interpreter does, in its own process, with its own environment."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from tests import conftest
from tests.conftest import cli, cli_env, zygote_for
from tests.zygote import under_coverage


@pytest.fixture
def zygote(store):
    """This worker's zygote, asked for in the fixture's phase of the test (pytest's variables differ)."""
    if under_coverage():
        pytest.skip("no zygote under coverage: every run is a fresh interpreter")
    found = zygote_for(cli_env())
    # Else every later run of this worker pays for its imports again: which variable changed since it started?
    assert found is not None, conftest._zygote and conftest._zygote.differences(cli_env())
    return found


def test_a_forked_run_ends_as_a_fresh_interpreter_does(tmp_path, zygote):
    for args in (["dry_run=true", "env.game=Pong", "seed=3"], ["feat=nope"], ["scale=smoke", "env.game=Breakot"]):
        forked, fresh = cli(args, cwd=tmp_path), cli(args, cwd=tmp_path, fresh=True)
        assert forked.returncode == fresh.returncode, (args, forked.stderr[-2000:], fresh.stderr[-2000:])

        def last_lines(out):
            return [line.split("] - ")[-1] for line in (out.stdout + out.stderr).strip().splitlines()[-2:]]

        assert last_lines(forked) == last_lines(fresh), args


def test_each_forked_run_sees_its_own_environment_and_is_its_own_process(tmp_path, zygote, monkeypatch):
    assert zygote.serves(cli_env())  # asked for in another phase of the test, with pytest's variables changed
    smoke = ["scale=smoke", "scale.total_steps=128", "env.game=Pong", "progress=false"]
    assert cli(smoke, cwd=tmp_path).returncode == 0
    assert "state=finished" in cli([*smoke, "dry_run=true"], cwd=tmp_path).stdout
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'other.db'}")
    assert "state=new" in cli([*smoke, "dry_run=true"], cwd=tmp_path).stdout  # the store this run was given
    # A variable read at import (here, where Python looks for modules) is not the zygote's to give.
    assert not zygote.serves({**zygote.env, "PYTHONPATH": str(tmp_path)})

    proc = cli(["scale=smoke", "scale.total_steps=100000", "progress=false"], cwd=tmp_path, background=True)
    time.sleep(1)
    parent = int(Path(f"/proc/{proc.pid}/stat").read_text().rpartition(")")[2].split()[1])
    assert parent == zygote.proc.pid and proc.pid != os.getpid()  # forked, not this process
    assert os.getpgid(proc.pid) == proc.pid  # its own session, as start_new_session gives
    os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL  # as subprocess reports a killed process
