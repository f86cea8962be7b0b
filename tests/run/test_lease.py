"""curiosity/run/lease.py: a live lease is respected and a dead one is not; a store silent past the lease
stops the run."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import pytest
import torch
from mlflow import MlflowClient

from curiosity.run.errors import RunInProgress
from curiosity.run.lease import Lease
from curiosity.schema import (
    CHECKPOINT_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    STOP_REASON_TAG,
)
from tests.conftest import cli
from tests.run.faults import checkpointed_run, log_of, only_run, steps_of, update_of
from tests.servers import wait_for

pytestmark = pytest.mark.slow


def test_a_live_lease_is_respected_and_a_dead_one_is_not(store):
    client = MlflowClient(store)
    run_id = client.create_run(client.create_experiment("leases")).info.run_id
    lease = Lease(client, run_id, seconds=60)
    future, past = f"{time.time() + 60:.3f}", f"{time.time() - 1:.3f}"
    live_elsewhere = {LEASE_TAG: "node-7:4242:abcd1234", LEASE_EXPIRES_TAG: future}
    with pytest.raises(RunInProgress, match="being trained by node-7:4242:abcd1234"):
        lease.check_free(live_elsewhere)
    lease.check_free({**live_elsewhere, LEASE_EXPIRES_TAG: past})  # silent for too long: dead
    here = socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lease.check_free({LEASE_TAG: f"{here}:{dead.pid}:abcd1234", LEASE_EXPIRES_TAG: future})  # gone from this host
    with pytest.raises(RunInProgress):
        lease.check_free({LEASE_TAG: f"{here}:{os.getppid()}:abcd1234", LEASE_EXPIRES_TAG: future})
    # A holder whose lease another launch took over learns it from its next heartbeat.
    held = Lease(client, run_id, seconds=0.4)
    held.acquire()
    client.set_tag(run_id, LEASE_TAG, "node-7:4242:abcd1234")
    wait_for(lambda: held.lost is not None, 10, "the heartbeat to notice")
    assert held.lost == f"lost the lease of run {run_id}: it was taken over by node-7:4242:abcd1234"
    held.release()
    assert client.get_run(run_id).data.tags[LEASE_TAG] == "node-7:4242:abcd1234"  # not its to remove


def test_a_store_silent_past_the_lease_stops_the_run_with_its_state_kept_locally(tmp_path, outage):
    server, args, spool = outage
    args = [*args, "tracking.lease_seconds=4"]  # renewed every second; not renewed for 4 s: lost
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    # The server is down past the lease: a re-launch could take the run over, so this launch stops.
    assert proc.wait(timeout=120) == 4, log_of(tmp_path)[-3000:]
    last = log_of(tmp_path).strip().splitlines()[-1]
    assert re.search(r"lost the lease of run \w+: the store has not answered for \d+ s, past "
                     r"tracking.lease_seconds=4, .*update \d+ is checkpointed in .*spool", last), last  # fmt: skip
    [local] = spool.glob("*.pt")
    held = torch.load(local, weights_only=True)["update"]
    with server() as uri:
        client, run = only_run(uri)
        assert run.info.status == "RUNNING" and STOP_REASON_TAG not in run.data.tags  # nothing written to it
        assert held > update_of(run.data.tags[CHECKPOINT_TAG])  # the updates trained meanwhile are kept
        out = cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-3000:]
        assert f"resuming from the local checkpoint {local} (update {held})" in out.stdout
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]
