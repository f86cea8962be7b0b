"""curiosity/run/store.py: a store that is down at launch starts nothing; what a launch finds for many run_keys."""

from __future__ import annotations

import re

import pytest
from mlflow import MlflowClient

from curiosity.run.store import RunState, lookup_state, lookup_states, prepare_experiment
from curiosity.schema import RUN_KEY_TAG
from tests.conftest import cli

pytestmark = pytest.mark.slow


def test_a_store_that_is_down_at_launch_starts_nothing_and_exits_75(tmp_path, outage):
    _, args, spool = outage  # the server is never started
    out = cli(args, cwd=tmp_path, timeout=120)
    assert out.returncode == 75, out.stderr[-3000:]
    message = r"the tracking store http://127.0.0.1:\d+ is unreachable .*nothing was started"
    assert re.search(message, out.stdout + out.stderr)
    assert not spool.exists()


def test_one_search_finds_each_run_keys_state_as_a_lookup_of_each_does(store, tmp_path):
    client = MlflowClient(store)
    experiment = prepare_experiment(store, "curiosity")
    for key, statuses in {"done": ["FAILED", "FINISHED"], "half": ["KILLED", "RUNNING"], "crashed": ["FAILED"]}.items():
        for status in statuses:
            run = client.create_run(experiment, tags={RUN_KEY_TAG: key})
            client.set_terminated(run.info.run_id, status)
    keys = ["done", "half", "crashed", "never"]
    states = lookup_states(store, "curiosity", keys)
    assert states == {key: lookup_state(store, "curiosity", key) for key in keys}
    assert states == {"done": RunState.FINISHED, "half": RunState.RESUMABLE, "crashed": RunState.RESUMABLE,
                      "never": RunState.NEW}  # fmt: skip
    assert lookup_states(store, "no-such-experiment", keys) == dict.fromkeys(keys, RunState.NEW)
    missing = f"sqlite:///{tmp_path / 'none' / 'mlflow.db'}"
    assert lookup_states(missing, "curiosity", keys) == dict.fromkeys(keys, RunState.NEW)
    assert not (tmp_path / "none").exists()  # looked up, not created
