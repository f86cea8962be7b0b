"""The MLflow run of one experiment identity, opened for training: found or created, its lease held,
its params, tags, metrics and curve written, and its end recorded (FINISHED, FAILED, or KILLED and resumable)."""

from __future__ import annotations

import contextlib
import csv
import logging
import socket
import tempfile
import time
from pathlib import Path

from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunTag

from curiosity.config import TrackingConfig
from curiosity.process import redact
from curiosity.run.errors import DiskFull, LeaseLost, RankLost, RunInProgress, TrackingOutage, stop_reason
from curiosity.run.lease import (
    LEASE_CONFIRM_S,
    Lease,
    bound_store_requests,
    holder_process,
    lease_tags,
    new_holder,
)
from curiosity.run.store import RunState, find_run, flock, prepare_experiment, sqlite_path, store_reachable
from curiosity.schema import (
    ALWAYS_LOGGED,
    CURVE_ARTIFACT,
    CURVE_INDEX,
    ERROR_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    PARENT_TAG,
    RUN_KEY_TAG,
    STOP_REASON_TAG,
    SWEEP_TAG,
    tracking_uri,
)

log = logging.getLogger(__name__)


def first_of_its_key(client: MlflowClient, experiment_id: str, run_key: str, run) -> None:
    """Launches that created a run for the same new run_key at once: the earliest run wins."""
    time.sleep(LEASE_CONFIRM_S)
    runs = client.search_runs([experiment_id], f"tags.{RUN_KEY_TAG} = '{run_key}'", max_results=50)
    first = min(runs, key=lambda r: (r.info.start_time, r.info.run_id))
    if first.info.run_id != run.info.run_id:
        client.delete_run(run.info.run_id)
        raise RunInProgress(f"run_key {run_key} was created at the same moment by another launch ({first.info.run_id})")


def record_killed(cfg: TrackingConfig, run_key: str, pid: int, reason: str) -> None:
    """The run of `run_key`, whose trainer (process `pid` on this host) was killed outright: KILLED,
    with `reason`, its lease released. Left as it is if it ended, or another process holds it now."""
    client = MlflowClient(tracking_uri(cfg))
    experiment = client.get_experiment_by_name(cfg.experiment)
    _, run = find_run(client, experiment.experiment_id, run_key) if experiment else (RunState.NEW, None)
    if run is None or run.info.status != "RUNNING":
        return
    if holder_process(run.data.tags.get(LEASE_TAG, "")) != (socket.gethostname(), pid):
        return
    client.set_tag(run.info.run_id, STOP_REASON_TAG, reason)
    for tag in (LEASE_TAG, LEASE_EXPIRES_TAG):
        client.delete_tag(run.info.run_id, tag)
    client.set_terminated(run.info.run_id, "KILLED")


class Tracker:
    """The MLflow run of one experiment identity: new, resumable (never FINISHED), or finished.

    `Tracker.open(...)` finds or creates the run and takes its lease; use the result as a context
    manager: it holds the lease while open, and on exit it marks the run FAILED (an error) or KILLED
    (a signal, Ctrl-C: resumable, with the reason) unless finish() was called.
    """

    def __init__(self, uri: str, run_key: str, experiment_id: str, client: MlflowClient, state: RunState, run,
                 lease: Lease | None, exit_stack: contextlib.ExitStack):  # fmt: skip
        self.uri, self.run_key, self.experiment_id, self.client = uri, run_key, experiment_id, client
        self.state, self.run, self.run_id, self.lease = state, run, run.info.run_id, lease
        self._exit_stack = exit_stack
        self._done = state == RunState.FINISHED

    @classmethod
    def open(
        cls, cfg: TrackingConfig, run_key: str, run_name: str, tags: dict[str, str], parent_run_id: str | None = None
    ) -> Tracker:
        """The run of `run_key`, ready: found (or created, a child of `parent_run_id`), its lease held."""
        uri = tracking_uri(cfg)
        bound_store_requests(uri, cfg.lease_seconds)  # no request outlasts the lease: the trainer learns it lost it
        experiment_id = prepare_experiment(uri, cfg.experiment)
        client = MlflowClient(uri)
        stack = contextlib.ExitStack()
        try:
            db = sqlite_path(uri)
            if db is not None:
                # One trainer per experiment identity on this machine; the kernel drops the lock if the process dies.
                lock = db.parent / "mlruns" / ".locks" / f"{run_key}.lock"
                if not stack.enter_context(flock(lock, blocking=False)):
                    raise RunInProgress(f"run_key {run_key} is being trained by another process on this machine")
            heartbeat = db is None
            state, run = find_run(client, experiment_id, run_key)
            lease = None
            if state == RunState.RESUMABLE:
                lease = Lease(client, run.info.run_id, cfg.lease_seconds, heartbeat)
                lease.acquire()
                client.update_run(run.info.run_id, status="RUNNING")
            elif state == RunState.NEW:
                holder = new_holder()
                tags = {**tags, RUN_KEY_TAG: run_key, **lease_tags(holder, cfg.lease_seconds)}
                if parent_run_id:
                    tags[PARENT_TAG] = parent_run_id
                    tags[SWEEP_TAG] = client.get_run(parent_run_id).data.tags.get(SWEEP_TAG, "")
                run = client.create_run(experiment_id, run_name=run_name, tags=tags)
                first_of_its_key(client, experiment_id, run_key, run)
                lease = Lease(client, run.info.run_id, cfg.lease_seconds, heartbeat, holder)
                lease.confirm(wait=False)  # first_of_its_key waited
            if lease is not None:
                stack.callback(lease.release)
        except BaseException:
            stack.close()
            raise
        return cls(uri, run_key, experiment_id, client, state, run, lease, stack)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if not self._done:
                if exc_type is not None and issubclass(exc_type, LeaseLost):
                    return False  # the run may be another launch's now: nothing of this one is written to it
                resumable = exc_type is not None and (
                    not issubclass(exc_type, Exception) or issubclass(exc_type, TrackingOutage | DiskFull | RankLost)
                )
                if exc is not None:
                    reason = redact(stop_reason(exc))[:5000]
                    self.set_tags({STOP_REASON_TAG if resumable else ERROR_TAG: reason})
                self.client.set_terminated(self.run_id, "KILLED" if resumable or exc is None else "FAILED")
        except Exception as err:  # the store is down: the original error is the one to report
            log.error("could not record the end of run %s (%s); it reads RUNNING until it is launched again",
                      self.run_id, str(err).splitlines()[0][:300])  # fmt: skip
        finally:
            self._exit_stack.close()
        return False

    def reachable(self) -> bool:
        return store_reachable(self.uri, self.client)

    def finish(self) -> None:
        tags = self.client.get_run(self.run_id).data.tags
        for stale in (ERROR_TAG, STOP_REASON_TAG):  # from earlier attempts of this run
            if stale in tags:
                self.client.delete_tag(self.run_id, stale)
        self.client.set_terminated(self.run_id, "FINISHED")
        self._done = True

    # -- params, tags, metrics -------------------------------------------------------------------

    def log_params(self, params: dict) -> None:
        """Log params not yet on the run (params are immutable, and a resumed run already has them)."""
        existing = self.client.get_run(self.run_id).data.params
        items = [Param(k, redact(str(v))[:6000]) for k, v in params.items() if k not in existing]
        for i in range(0, len(items), 100):
            self.client.log_batch(self.run_id, params=items[i : i + 100])

    def set_tags(self, tags: dict[str, str]) -> None:
        items = [RunTag(k, str(v)) for k, v in tags.items()]
        self.client.log_batch(self.run_id, tags=items)

    def log_rows(self, rows: list[dict]) -> None:
        """Each row: {'step': agent steps, metric: value, ...}; NaN is logged as NaN, never dropped."""
        now = int(time.time() * 1000)
        metrics = [
            Metric(key, float(value), now, int(row["step"]))
            for row in rows
            for key, value in row.items()
            if key not in CURVE_INDEX
        ]
        for i in range(0, len(metrics), 1000):
            self.client.log_batch(self.run_id, metrics=metrics[i : i + 1000])

    def log_curve(self, rows: list[dict]) -> None:
        """The whole learning curve as one CSV artifact: a row per update, every metric a column."""
        keys = [*CURVE_INDEX, *sorted({k for row in rows for k in row} - set(CURVE_INDEX))]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / Path(CURVE_ARTIFACT).name
            with open(path, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=keys)
                writer.writeheader()
                writer.writerows(rows)
            self.log_artifact(path, str(Path(CURVE_ARTIFACT).parent))

    def last_logged_step(self) -> int:
        history = self.client.get_metric_history(self.run_id, ALWAYS_LOGGED)
        return max((m.step for m in history), default=-1)

    # -- artifacts (checkpoints: curiosity/run/checkpoints.py) -------------------------------------------

    def log_artifact(self, local_path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(local_path), artifact_path)
