"""curiosity/run/checkpoints.py: a damaged checkpoint falls back to the previous one; none usable is one line."""

from __future__ import annotations

import logging
import re

import pytest
import torch
from mlflow import MlflowClient

from curiosity.run.checkpoints import load_checkpoint
from curiosity.run.errors import CheckpointError
from curiosity.run.trainer import train
from curiosity.schema import (
    CHECKPOINT_SHA_TAG,
    CHECKPOINT_TAG,
    PREVIOUS_CHECKPOINT_TAG,
)
from tests.run.faults import artifact_file, crashed_run, only_run, update_of

pytestmark = pytest.mark.slow


def test_a_damaged_latest_checkpoint_falls_back_to_the_previous_one(faulty, store, tmp_path, caplog):
    caplog.set_level(logging.INFO)
    cfg, switch = crashed_run(faulty, tmp_path, checkpoint_minutes=0)
    client, run = only_run(store)
    latest, previous = run.data.tags[CHECKPOINT_TAG], run.data.tags[PREVIOUS_CHECKPOINT_TAG]
    assert (update_of(latest), update_of(previous)) == (2, 1)
    assert sorted(a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")) == [previous, latest]
    path = artifact_file(run, latest)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a crash mid-write, or a bad disk
    switch.unlink()
    assert train(cfg) == "finished"
    assert re.search(r"checkpoint checkpoints/checkpoint-0000002.pt of run \w+ is unusable \(.*sha256", caplog.text)
    assert "resumed from update 1" in caplog.text
    _, after = only_run(store)
    assert after.info.status == "FINISHED" and update_of(after.data.tags[CHECKPOINT_TAG]) == 5


def test_no_usable_checkpoint_is_a_one_line_error_and_a_foreign_one_is_refused(faulty, store, tmp_path):
    crashed_run(faulty, tmp_path, checkpoint_minutes=0, seed=0)
    crashed_run(faulty, tmp_path, checkpoint_minutes=0, seed=1)
    client = MlflowClient(store)
    a, b = sorted(client.search_runs([client.get_experiment_by_name("curiosity").experiment_id]),
                  key=lambda r: r.data.tags["seed"])  # fmt: skip
    # Another run's checkpoint put in place of b's newest (as a store without hashes would let pass).
    artifact_file(b, b.data.tags[CHECKPOINT_TAG]).write_bytes(
        artifact_file(a, a.data.tags[CHECKPOINT_TAG]).read_bytes()
    )
    client.delete_tag(b.info.run_id, CHECKPOINT_SHA_TAG)
    expect = {"run_key": b.data.tags["run_key"], "run_id": b.info.run_id}
    uri = store

    def load(path):
        return torch.load(path, weights_only=True)

    state = load_checkpoint(client, uri, b.info.run_id, load, expect)
    assert state["update"] == 1 and state["run_id"] == b.info.run_id  # the previous, its own
    # Both damaged: a clear error, no raw torch advice.
    artifact_file(b, b.data.tags[PREVIOUS_CHECKPOINT_TAG]).write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"no usable checkpoint for run \w+ .*mlflow runs delete") as err:
        load_checkpoint(client, uri, b.info.run_id, load, expect)
    assert "weights_only=False" not in str(err.value) and "\n" not in str(err.value)
