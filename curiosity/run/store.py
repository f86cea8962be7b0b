"""The MLflow store: created once, its experiment, and what it holds for one experiment identity (run_key).

Embedded by default: a SQLite file in the working directory, the same default as MLflow's own, so
`mlflow ui` started there shows every run. `MLFLOW_TRACKING_URI` or `tracking.uri` points elsewhere
(a tracking server). Everything goes through an explicit MlflowClient: no fluent, process-global
active run, which would leak between jobs that share a worker process.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from enum import StrEnum
from pathlib import Path
from typing import Any

import requests
from mlflow import MlflowClient
from mlflow.exceptions import MlflowException
from sqlalchemy.exc import SQLAlchemyError

from curiosity.run.errors import TrackingOutage
from curiosity.schema import ALSO_IN_SWEEP_TAG, EXPERIMENT_TAGS, PARENT_TAG, RUN_KEY_TAG

log = logging.getLogger(__name__)

# What a store that cannot be reached raises: no connection (requests' errors, the OS's), the
# database's driver (SQLAlchemy: a locked, missing or unreadable file, a refused connection), or
# MLflow's own wrapping of either once its retries are spent.
UNREACHABLE = (requests.RequestException, OSError, SQLAlchemyError, MlflowException)


class RunState(StrEnum):
    """What a launch finds for its run_key: nothing yet, a run to resume (never FINISHED), or a finished one."""

    NEW = "new"
    RESUMABLE = "resumable"
    FINISHED = "finished"


def store_reachable(uri: str, client: MlflowClient | None = None) -> bool:
    """One cheap request, without MLflow's retries: a server's /health, or any read from a database store.

    Only a failure to reach the store counts as unreachable; any other error is a bug, and raised."""
    try:
        if uri.startswith(("http://", "https://")):
            timeout = min(5, int(os.environ.get("MLFLOW_HTTP_REQUEST_TIMEOUT", 5)))  # within the lease's bound
            return requests.get(uri.rstrip("/") + "/health", timeout=timeout).status_code < 500  # 401 from a proxy: up
        (client or MlflowClient(uri)).search_experiments(max_results=1)
        return True
    except UNREACHABLE:
        return False


def busy(err: BaseException) -> bool:
    """Whether a write failed on a store that is up but cannot take it now, while a health check still
    answers: SQLite's write lock held by other writers past MLflow's own wait for it (`PRAGMA
    busy_timeout = 20000`), or a tracking server whose database is down or restarting (it answers
    TEMPORARILY_UNAVAILABLE, and its /health does not ask the database)."""
    if getattr(err, "error_code", None) == "TEMPORARILY_UNAVAILABLE" or "database is locked" in str(err):
        return True
    return err.__cause__ is not None and busy(err.__cause__)


def sqlite_path(uri: str) -> Path | None:
    return Path(uri[len("sqlite:///") :]) if uri.startswith("sqlite:///") else None


@contextlib.contextmanager
def flock(path: Path, blocking: bool = True):
    """An exclusive lock on `path` (created): yields False instead of waiting when not blocking and taken."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _store_lock(uri: str):
    """Serialise store set-up: parallel first writers on a fresh SQLite file fail in MLflow's migrations."""
    db = sqlite_path(uri)
    return flock(db.with_name(db.name + ".lock")) if db else contextlib.nullcontext(True)


def prepare_experiment(uri: str, experiment: str) -> str:
    """Create the store (once) and the experiment if needed; returns the experiment id.

    Parallel first launches against a fresh server race to create the experiment: the loser finds it.
    """
    with _store_lock(uri):
        client = MlflowClient(uri)
        exp = client.get_experiment_by_name(experiment)
        if exp is not None and exp.lifecycle_stage != "active":
            raise RuntimeError(
                f"MLflow experiment {experiment!r} is deleted; restore it (mlflow experiments restore) "
                "or choose another with tracking.experiment=<name>"
            )
        if exp is not None:
            return exp.experiment_id
        db = sqlite_path(uri)
        location = (db.parent / "mlruns" / experiment).as_uri() if db else None
        try:
            # Without the kind, MLflow 3's UI opens an experiment as a GenAI one (a tracing wizard).
            return client.create_experiment(experiment, artifact_location=location, tags=EXPERIMENT_TAGS)
        except MlflowException as err:
            exp = client.get_experiment_by_name(experiment)
            if exp is None:
                raise
            log.debug("experiment %s was created by a parallel launch (%s)", experiment, err.error_code)
            return exp.experiment_id


def find_run(client: MlflowClient, experiment_id: str, run_key: str):
    """(state, run) of an experiment identity: (FINISHED, run), (RESUMABLE, newest run) or (NEW, None)."""
    runs = client.search_runs(
        [experiment_id], f"tags.{RUN_KEY_TAG} = '{run_key}'", order_by=["attributes.start_time DESC"], max_results=50
    )
    return state_of(runs)


def state_of(runs: list) -> tuple[RunState, Any]:
    """(state, run) of one run_key's runs, newest first."""
    finished = [r for r in runs if r.info.status == "FINISHED"]
    if finished:
        return RunState.FINISHED, finished[0]
    return (RunState.RESUMABLE, runs[0]) if runs else (RunState.NEW, None)


def share_with_sweep(uri: str, experiment: str, run_key: str, parent_run_id: str | None) -> None:
    """A sweep that finds a cell already finished (by another sweep) counts that run as its own: tag it."""
    if not parent_run_id:
        return
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    state, run = find_run(client, exp.experiment_id, run_key) if exp else (RunState.NEW, None)
    if run is not None and state == RunState.FINISHED and run.data.tags.get(PARENT_TAG) != parent_run_id:
        client.set_tag(run.info.run_id, ALSO_IN_SWEEP_TAG.format(parent_run_id), "true")


def lookup_run(uri: str, experiment: str, run_key: str):
    """(state, run) that a launch would find for this run_key, without creating a store, an experiment or a run."""
    db = sqlite_path(uri)
    if db is not None and not db.exists():
        return RunState.NEW, None
    client = MlflowClient(uri)
    try:
        exp = client.get_experiment_by_name(experiment)
        return (RunState.NEW, None) if exp is None else find_run(client, exp.experiment_id, run_key)
    except Exception as err:
        if store_reachable(uri, client):
            raise
        raise TrackingOutage(
            f"the tracking store {uri} is unreachable ({str(err).splitlines()[0][:300]}); nothing was started"
        ) from err


def lookup_state(uri: str, experiment: str, run_key: str) -> RunState:
    return lookup_run(uri, experiment, run_key)[0]


def lookup_states(uri: str, experiment: str, run_keys: list[str]) -> dict[str, RunState]:
    """`lookup_state` of many run_keys at once: one search of the experiment, not one per key."""
    db = sqlite_path(uri)
    if db is not None and not db.exists():
        return dict.fromkeys(run_keys, RunState.NEW)
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    runs: dict[str, list] = {key: [] for key in run_keys}
    token, newest_first = None, ["attributes.start_time DESC"]
    while exp is not None:
        query = f"tags.{RUN_KEY_TAG} != ''"
        page = client.search_runs([exp.experiment_id], query, order_by=newest_first, max_results=5000, page_token=token)
        for run in page:
            runs.get(run.data.tags[RUN_KEY_TAG], []).append(run)
        token = page.token
        if not token:
            break
    return {key: state_of(found)[0] for key, found in runs.items()}
