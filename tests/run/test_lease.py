"""curiosity/run/lease.py: a live lease is respected and a dead one is not; a store silent past the lease
(stopped, or on a path that never answers) stops the run; no store request outlasts the lease."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time

import pytest
import torch
from mlflow import MlflowClient
from mlflow.exceptions import MlflowException
from urllib3.exceptions import ConnectTimeoutError
from urllib3.util.retry import Retry

from curiosity.config import ConfigError
from curiosity.run.errors import RunInProgress
from curiosity.run.lease import HTTP_SETTINGS, Lease, bound_store_requests, longest_request, store_request_limits
from curiosity.schema import (
    CHECKPOINT_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    STOP_REASON_TAG,
)
from tests.conftest import cli
from tests.run.faults import checkpointed_run, log_of, only_run, steps_of, update_of
from tests.servers import StallingProxy, wait_for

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
    held = Lease(client, run_id, seconds=2)
    held.acquire()
    client.set_tag(run_id, LEASE_TAG, "node-7:4242:abcd1234")
    wait_for(lambda: held.lost is not None, 10, "the heartbeat to notice")
    assert held.lost == f"lost the lease of run {run_id}: it was taken over by node-7:4242:abcd1234"
    held.release()
    assert client.get_run(run_id).data.tags[LEASE_TAG] == "node-7:4242:abcd1234"  # not its to remove


def test_a_store_that_hangs_past_the_lease_stops_the_run_with_its_state_kept_locally(tmp_path, outage):
    server, args, spool = outage
    args = [*args, "tracking.lease_seconds=4"]  # renewed every second; not renewed for 4 s: lost
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)

        def checkpointed_twice() -> bool:
            if proc.poll() is not None:
                raise RuntimeError(f"the run exited {proc.returncode}: {log_of(tmp_path)[-3000:]}")
            return update_of(checkpointed_run(uri).data.tags[CHECKPOINT_TAG]) >= 2

        wait_for(checkpointed_twice, 240, "update 2's checkpoint")
        # Stopped, the server accepts connections and answers nothing: no request fails, none returns.
        os.killpg(uri.pgid, signal.SIGSTOP)
        try:
            code = proc.wait(timeout=60)  # a re-launch could take the run over: this launch stops meanwhile
        finally:
            os.killpg(uri.pgid, signal.SIGCONT)
        assert code == 4, log_of(tmp_path)[-3000:]
        last = log_of(tmp_path).strip().splitlines()[-1]
        assert re.search(r"lost the lease of run \w+: the store has not answered for \d+ s, past "
                         r"tracking.lease_seconds=4, .*update \d+ is checkpointed in .*spool", last), last  # fmt: skip
        [local] = spool.glob("*.pt")
        held = torch.load(local, weights_only=True)["update"]
        client, run = only_run(uri)
        assert run.info.status == "RUNNING" and STOP_REASON_TAG not in run.data.tags  # nothing written to it
        assert held > update_of(run.data.tags[CHECKPOINT_TAG])  # the updates trained meanwhile are kept
        out = cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-3000:]
        assert f"resuming from the local checkpoint {local} (update {held})" in out.stdout
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]  # each once


def test_a_path_that_never_answers_loses_the_lease_while_its_renewal_hangs(outage, monkeypatch):
    server = outage[0]
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "60")  # MLflow's kind of wait: the renewal outlasts the lease
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    with server() as uri, StallingProxy(int(uri.rsplit(":", 1)[1])) as path:
        client = MlflowClient(path.uri)
        run_id = client.create_run(client.create_experiment("hung")).info.run_id
        lease = Lease(client, run_id, seconds=4)
        lease.acquire()
        path.stall()
        stalled = time.monotonic()
        wait_for(lambda: lease.lost is not None, 15, "the lease to count as lost")
        assert 4 - 1.5 < time.monotonic() - stalled < 4 + 1.5  # silent since the last renewal, 0-1 s before the stall
        words = r"the store has not answered for \d+ s, past tracking.lease_seconds=4, so another launch may take"
        assert re.fullmatch(rf"lost the lease of run {run_id}: {words} the run over", lease.lost)
        assert lease._thread.is_alive() and lease._lost is None  # the renewal is still waiting for an answer
        # With the settings a run gets, the same request gives up within half the lease.
        monkeypatch.delenv("MLFLOW_HTTP_REQUEST_TIMEOUT")
        monkeypatch.delenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES")
        bound_store_requests(path.uri, 4)
        assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "1"
        asked = time.monotonic()
        with pytest.raises(MlflowException, match="timeout"):
            client.get_run(run_id)
        assert time.monotonic() - asked < 2 + 0.5
    lease.release()  # the proxy closed: the hung renewal fails at once


def test_no_store_request_outlasts_half_the_lease():
    for backoff in (1, 2, 7):  # urllib3's own sleeps before each retry, as MLflow configures it
        retry, sleeps = Retry(total=5, backoff_factor=backoff), []
        for _ in range(5):
            retry = retry.increment("GET", "/", error=ConnectTimeoutError())
            sleeps.append(retry.get_backoff_time())
        assert longest_request(3, 5, backoff) == 6 * 2 * 3 + sum(sleeps)
    for seconds in (4, 8, 15, 60, 64, 120, 600, 3600):
        limits = store_request_limits(seconds)
        assert longest_request(*limits.values()) <= seconds / 2, (seconds, limits)
        assert limits["MLFLOW_HTTP_REQUEST_TIMEOUT"] >= min(5, seconds // 4)  # as long a wait as the lease allows


def test_store_request_settings_that_outlast_the_lease_are_refused(monkeypatch):
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "120")
    monkeypatch.delenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", raising=False)
    monkeypatch.delenv("MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR", raising=False)
    with pytest.raises(ConfigError, match=r"^MLFLOW_HTTP_REQUEST_TIMEOUT=120 let one request to the tracking server "
                       r"take up to 722 s, not less than tracking.lease_seconds=120: .* unset them \(the run then "
                       r"uses MLFLOW_HTTP_REQUEST_TIMEOUT=9, MLFLOW_HTTP_REQUEST_MAX_RETRIES=2, "
                       r"MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR=1\) or raise tracking.lease_seconds$"):  # fmt: skip
        bound_store_requests("http://127.0.0.1:5000", 120)
    bound_store_requests("sqlite:///mlflow.db", 120)  # no HTTP requests: nothing to bound, nothing refused
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "15")  # the user's own, within the lease: kept
    bound_store_requests("https://tracking.example", 120)
    assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "15" and os.environ["MLFLOW_HTTP_REQUEST_MAX_RETRIES"] == "2"
    # What this process set for one run is not the user's: a later run with a shorter lease gets its own.
    monkeypatch.delenv("MLFLOW_HTTP_REQUEST_TIMEOUT")
    bound_store_requests("https://tracking.example", 120)
    assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "9"
    bound_store_requests("https://tracking.example", 4)
    assert [os.environ[name] for name in HTTP_SETTINGS] == ["1", "0", "1"]
