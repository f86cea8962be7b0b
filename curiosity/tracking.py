"""MLflow tracking: the store, one run per experiment identity (run_key), metrics, artifacts, checkpoints.

Embedded by default: a SQLite file in the working directory, the same default as MLflow's own, so
`mlflow ui` started there shows every run. `MLFLOW_TRACKING_URI` or `tracking.uri` points elsewhere
(a tracking server). Everything goes through an explicit MlflowClient: no fluent, process-global
active run, which would leak between jobs that share a worker process.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import logging
import os
import socket
import subprocess
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mlflow
import requests
from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

from curiosity.config import TrackingConfig
from curiosity.process import alive
from curiosity.schema import (
    ALSO_IN_SWEEP_TAG,
    ALWAYS_LOGGED,
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CHECKPOINT_SHA_TAG,
    CHECKPOINT_TAG,
    CURVE_ARTIFACT,
    CURVE_INDEX,
    ERROR_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    PARENT_TAG,
    PREVIOUS_CHECKPOINT_TAG,
    PREVIOUS_SHA_TAG,
    RUN_KEY_TAG,
    STOP_REASON_TAG,
    SWEEP_TAG,
    redact,
    tracking_uri,
)

log = logging.getLogger(__name__)

PARENT_RUN_ENV = "CURIOSITY_PARENT_RUN_ID"  # set by the sweep callback: the sweep's parent run
EXPERIMENT_TAGS = {"mlflow.experimentKind": "custom_model_development"}  # MLflow 3: model training, not GenAI
LEASE_CONFIRM_S = 0.5  # two launches that write the lease at once both read it back after this; one wins


class RunInProgress(RuntimeError):
    """The same experiment is being trained by another live process (on this machine or another)."""


class CheckpointError(RuntimeError):
    """No checkpoint of the run can be used: the message says which were tried and why."""


class Diverged(RuntimeError):
    """A quantity that must be finite is not: the run stops FAILED at that update, its last good checkpoint kept."""


class TrackingOutage(RuntimeError):
    """The tracking store stayed unreachable past tracking.outage_minutes: the newest state is on local disk."""


class LeaseLost(RuntimeError):
    """This launch no longer holds its run's lease (taken over, or not renewed for lease_seconds): it stops."""


class DiskFull(RuntimeError):
    """A checkpoint or its metrics did not fit on the disk (or quota): the run stops resumable, its last one kept."""


def full_disk(err: BaseException | None) -> bool:
    """Whether this error, or one it came from, is a full disk or quota (MLflow and SQLAlchemy wrap the OS's)."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if any(words in str(err) for words in ("No space left on device", "database or disk is full")):
            return True
        err = err.__cause__ or err.__context__
    return False


class Preempted(BaseException):
    """SIGTERM (a scheduler's preemption or time limit): checkpoint, mark the run resumable (KILLED), exit.

    A BaseException, like KeyboardInterrupt, so that no `except Exception` on the way swallows it.
    `requeue`, set when submitit asked for a requeue (SIGUSR2), is submitit's own signal handler:
    called once the checkpoint is saved, it requeues the SLURM job, which then resumes the run.
    """

    requeue: Callable | None = None


def stop_reason(err: BaseException) -> str:
    """What stopped a run, in the one wording its last log line, its tag and its sweep's outcome share."""
    if isinstance(err, KeyboardInterrupt):
        return "SIGINT (Ctrl-C): interrupted; resumable from its last checkpoint"
    if isinstance(err, Preempted | DiskFull | LeaseLost):
        return str(err)  # "SIGTERM: preempted; resumable from its last checkpoint", "disk full: ...", ...
    return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__


def store_reachable(uri: str, client: MlflowClient | None = None) -> bool:
    """One cheap request, without MLflow's retries: a server's /health, or any read from a database store."""
    try:
        if uri.startswith(("http://", "https://")):
            return requests.get(uri.rstrip("/") + "/health", timeout=5).status_code < 500  # 401 from a proxy: up
        (client or MlflowClient(uri)).search_experiments(max_results=1)
        return True
    except Exception:
        return False


def sqlite_path(uri: str) -> Path | None:
    return Path(uri[len("sqlite:///") :]) if uri.startswith("sqlite:///") else None


@contextlib.contextmanager
def _flock(path: Path, blocking: bool = True):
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
    return _flock(db.with_name(db.name + ".lock")) if db else contextlib.nullcontext(True)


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


def git_sha() -> str:
    root = Path(__file__).resolve().parent.parent

    def git(*args):
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else ""

    try:
        sha = git("rev-parse", "--verify", "-q", "HEAD")
        if sha and git("status", "--porcelain", "--untracked-files=no"):
            sha += "-dirty"
        return sha or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def find_run(client: MlflowClient, experiment_id: str, run_key: str):
    """(state, run) of an experiment identity: ('finished', run), ('resumable', newest run) or ('new', None)."""
    runs = client.search_runs(
        [experiment_id], f"tags.run_key = '{run_key}'", order_by=["attributes.start_time DESC"], max_results=50
    )
    finished = [r for r in runs if r.info.status == "FINISHED"]
    if finished:
        return "finished", finished[0]
    return ("resumable", runs[0]) if runs else ("new", None)


def share_with_sweep(uri: str, experiment: str, run_key: str, parent_run_id: str | None) -> None:
    """A sweep that finds a cell already finished (by another sweep) counts that run as its own: tag it."""
    if not parent_run_id:
        return
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    state, run = find_run(client, exp.experiment_id, run_key) if exp else ("new", None)
    if run is not None and state == "finished" and run.data.tags.get(PARENT_TAG) != parent_run_id:
        client.set_tag(run.info.run_id, ALSO_IN_SWEEP_TAG.format(parent_run_id), "true")


def lookup_state(uri: str, experiment: str, run_key: str) -> str:
    """What a launch would do with this run_key, without creating a store, an experiment or a run."""
    db = sqlite_path(uri)
    if db is not None and not db.exists():
        return "new"
    client = MlflowClient(uri)
    try:
        exp = client.get_experiment_by_name(experiment)
        return "new" if exp is None else find_run(client, exp.experiment_id, run_key)[0]
    except Exception as err:
        if store_reachable(uri, client):
            raise
        raise TrackingOutage(
            f"the tracking store {uri} is unreachable ({str(err).splitlines()[0][:300]}); nothing was started"
        ) from err


class Lease:
    """Which process trains a run, on any store: a tag that a heartbeat thread renews.

    A holder that has not renewed for `seconds` counts as dead (a killed job, a lost node), and so
    does one on this host whose process is gone, so a requeued or re-launched job resumes at once.
    MLflow has no compare-and-set, so a new holder writes the tag, waits LEASE_CONFIRM_S and reads
    it back: of launches that write at once, the last writer wins and the others step back. The
    heartbeat also checks the tag, and `lost` tells the trainer if another process took it over, or
    if the store has not let it renew for longer than `seconds`: past then another launch may take
    the run over, so this one must stop rather than train on beside it.
    On SQLite (one machine by design) the file lock already excludes a second trainer and a dead
    holder is recognised by its pid, so there is no heartbeat: no second writer thread on the file.
    """

    def __init__(self, client: MlflowClient, run_id: str, seconds: float, heartbeat: bool = True):
        self.client, self.run_id, self.seconds, self.heartbeat = client, run_id, seconds, heartbeat
        self.holder = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.lost: str | None = None
        self.renewed = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tags(self) -> dict[str, str]:
        return {LEASE_TAG: self.holder, LEASE_EXPIRES_TAG: f"{time.time() + self.seconds:.3f}"}

    def check_free(self, tags: dict[str, str]) -> None:
        holder = tags.get(LEASE_TAG)
        if not holder or holder == self.holder or time.time() > float(tags.get(LEASE_EXPIRES_TAG) or 0):
            return
        host, _, rest = holder.partition(":")
        if host == socket.gethostname() and not alive(int(rest.partition(":")[0] or 0)):
            return  # its process on this host is gone
        raise RunInProgress(
            f"run {self.run_id} is being trained by {holder} (lease renewed until "
            f"{time.strftime('%H:%M:%S', time.localtime(float(tags[LEASE_EXPIRES_TAG])))}); "
            f"if that process is dead, re-launch after then"
        )

    def acquire(self) -> None:
        self.check_free(self.client.get_run(self.run_id).data.tags)
        self.client.log_batch(self.run_id, tags=[RunTag(k, v) for k, v in self.tags().items()])
        self.confirm()

    def confirm(self, wait: bool = True) -> None:
        if wait:
            time.sleep(LEASE_CONFIRM_S)
        holder = self.client.get_run(self.run_id).data.tags.get(LEASE_TAG)
        if holder != self.holder:
            raise RunInProgress(f"run {self.run_id} was taken by {holder}, launched at the same moment")
        if self.heartbeat:
            self._thread = threading.Thread(target=self._heartbeat, name="curiosity-lease", daemon=True)
            self._thread.start()

    def _heartbeat(self) -> None:
        self.renewed = time.monotonic()
        while not self._stop.wait(self.seconds / 4):
            try:
                holder = self.client.get_run(self.run_id).data.tags.get(LEASE_TAG)
                if holder != self.holder:
                    self.lost = f"lost the lease of run {self.run_id}: it was taken over by {holder}"
                    return
                expires = self.tags()[LEASE_EXPIRES_TAG]
                self.client.log_batch(self.run_id, tags=[RunTag(LEASE_EXPIRES_TAG, expires)])
                self.renewed = time.monotonic()
            except Exception as err:  # an outage: within the lease, the trainer rides it out
                silent = time.monotonic() - self.renewed
                log.warning("could not renew the lease of run %s for %.0f s: %s", self.run_id, silent,
                            str(err).splitlines()[0][:300])  # fmt: skip
                if silent > self.seconds:
                    self.lost = (f"lost the lease of run {self.run_id}: the store has not answered for {silent:.0f} s, "
                                 f"past tracking.lease_seconds={self.seconds:g}, so another launch may take the run "
                                 "over")  # fmt: skip
                    return

    def release(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self.lost is None:
            with contextlib.suppress(Exception):
                if self.client.get_run(self.run_id).data.tags.get(LEASE_TAG) == self.holder:
                    self.client.delete_tag(self.run_id, LEASE_TAG)
                    self.client.delete_tag(self.run_id, LEASE_EXPIRES_TAG)  # no expiry left of a lease that is gone


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_checkpoint(
    client: MlflowClient, uri: str, run_id: str, load_fn: Callable[[Path], dict], expect: dict | None = None
) -> dict | None:
    """A run's newest usable checkpoint (None if it never saved one).

    The newest is checked against its recorded sha256 and, with `expect`, against the run it must
    belong to ({'run_key': ..., 'run_id': ...}); if it fails, the previous one is tried. If none is
    usable, CheckpointError says which were tried and why.
    """
    tags = client.get_run(run_id).data.tags
    candidates = [(tags.get(CHECKPOINT_TAG), tags.get(CHECKPOINT_SHA_TAG))]
    candidates.append((tags.get(PREVIOUS_CHECKPOINT_TAG), tags.get(PREVIOUS_SHA_TAG)))
    problems: list[str] = []
    for path, sha in candidates:
        if not path:
            continue
        try:
            with tempfile.TemporaryDirectory() as tmp:
                local = Path(mlflow.artifacts.download_artifacts(
                    run_id=run_id, artifact_path=path, dst_path=tmp, tracking_uri=uri))  # fmt: skip
                if sha and _sha256(local) != sha:
                    raise CheckpointError("its content does not match the sha256 recorded when it was saved")
                state = load_fn(local)
            for key, value in (expect or {}).items():
                if state.get(key) != value:
                    raise CheckpointError(f"it belongs to {key} {state.get(key)}, not {value}")
            if problems:
                log.warning("resuming from the previous checkpoint %s instead", path)
            return state
        except Exception as err:
            reason = f"{type(err).__name__}: {str(err).splitlines()[0][:200] if str(err) else ''}"
            problems.append(f"{path}: {reason}")
            log.error("checkpoint %s of run %s is unusable (%s)", path, run_id, reason)
    if problems:
        raise CheckpointError(
            f"no usable checkpoint for run {run_id} ({'; '.join(problems)}); to train it from scratch, "
            f"delete the run (mlflow runs delete --run-id {run_id})"
        )
    return None


class Tracker:
    """The MLflow run of one experiment identity: new, resumable (never FINISHED), or finished.

    Use as a context manager: it holds the run's lease while open, and on exit it marks the run
    FAILED (an error) or KILLED (a signal, Ctrl-C: resumable, with the reason) unless finish() was called.
    """

    def __init__(
        self, cfg: TrackingConfig, run_key: str, run_name: str, tags: dict[str, str], parent_run_id: str | None = None
    ):
        self.uri = tracking_uri(cfg)
        self.run_key = run_key
        self.experiment_id = prepare_experiment(self.uri, cfg.experiment)
        self.client = MlflowClient(self.uri)
        self._exit_stack = contextlib.ExitStack()
        self.lease: Lease | None = None
        db = sqlite_path(self.uri)
        if db is not None:
            # One trainer per experiment identity on this machine; the kernel drops the lock if the process dies.
            lock = db.parent / "mlruns" / ".locks" / f"{run_key}.lock"
            if not self._exit_stack.enter_context(_flock(lock, blocking=False)):
                self._exit_stack.close()
                raise RunInProgress(f"run_key {run_key} is being trained by another process on this machine")
        try:
            self._open(cfg, run_name, tags, parent_run_id)
        except BaseException:
            self._exit_stack.close()
            raise

    def _open(self, cfg: TrackingConfig, run_name: str, tags: dict[str, str], parent_run_id: str | None) -> None:
        self.state, run = find_run(self.client, self.experiment_id, self.run_key)
        heartbeat = sqlite_path(self.uri) is None
        if self.state == "resumable":
            self.lease = Lease(self.client, run.info.run_id, cfg.lease_seconds, heartbeat)
            self.lease.acquire()
            self.client.update_run(run.info.run_id, status="RUNNING")
        elif self.state == "new":
            tags = {**tags, RUN_KEY_TAG: self.run_key}
            if parent_run_id:
                tags[PARENT_TAG] = parent_run_id
                tags[SWEEP_TAG] = self.client.get_run(parent_run_id).data.tags.get(SWEEP_TAG, "")
            lease = Lease(self.client, "", cfg.lease_seconds, heartbeat)
            run = self.client.create_run(self.experiment_id, run_name=run_name, tags={**tags, **lease.tags()})
            lease.run_id = run.info.run_id
            self.lease = lease
            self._first_of_its_key(run)
            lease.confirm(wait=False)  # _first_of_its_key waited
        if self.lease is not None:
            self._exit_stack.callback(self.lease.release)
        self.run_id = run.info.run_id
        self.run = run
        self._done = self.state == "finished"

    def _first_of_its_key(self, run) -> None:
        """Launches that created a run for the same new run_key at once: the earliest run wins."""
        time.sleep(LEASE_CONFIRM_S)
        runs = self.client.search_runs([self.experiment_id], f"tags.{RUN_KEY_TAG} = '{self.run_key}'", max_results=50)
        first = min(runs, key=lambda r: (r.info.start_time, r.info.run_id))
        if first.info.run_id != run.info.run_id:
            self.client.delete_run(run.info.run_id)
            raise RunInProgress(
                f"run_key {self.run_key} was created at the same moment by another launch ({first.info.run_id})"
            )

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if not self._done:
                if exc_type is not None and issubclass(exc_type, LeaseLost):
                    return False  # the run may be another launch's now: nothing of this one is written to it
                resumable = exc_type is not None and (
                    not issubclass(exc_type, Exception) or issubclass(exc_type, TrackingOutage | DiskFull)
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

    # -- artifacts and checkpoints -----------------------------------------------------------------

    def log_artifact(self, local_path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(local_path), artifact_path)

    def save_checkpoint(self, save_fn: Callable[[Path], Any], update: int) -> None:
        """Upload a new checkpoint, verify the upload, point the tags at it, then drop the one before the previous.

        The newest and the previous checkpoint are always complete uploads with recorded hashes, so a
        crash at any moment, or a checkpoint damaged later, still leaves one to resume from.
        """
        tags = self.client.get_run(self.run_id).data.tags
        name = f"{CHECKPOINT_DIR}/{CHECKPOINT_NAME.format(update)}"
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / Path(name).name
            save_fn(path)
            sha, size = _sha256(path), path.stat().st_size
            self.log_artifact(path, CHECKPOINT_DIR)
        uploaded = {a.path: a.file_size for a in self.client.list_artifacts(self.run_id, CHECKPOINT_DIR)}
        if uploaded.get(name) != size:
            raise CheckpointError(f"checkpoint {name} was uploaded incompletely ({uploaded.get(name)} of {size} bytes)")
        latest = tags.get(CHECKPOINT_TAG)
        new_tags = {CHECKPOINT_TAG: name, CHECKPOINT_SHA_TAG: sha}
        if latest and latest != name:
            new_tags |= {PREVIOUS_CHECKPOINT_TAG: latest, PREVIOUS_SHA_TAG: tags.get(CHECKPOINT_SHA_TAG, "")}
        self.set_tags(new_tags)
        for stale in sorted(p for p in uploaded if p not in (name, latest)):  # older ones, and orphaned uploads
            try:
                get_artifact_repository(self.run.info.artifact_uri, tracking_uri=self.uri).delete_artifacts(stale)
            except Exception as err:  # some artifact stores cannot delete; the old file just stays
                log.warning("could not delete old checkpoint %s: %s", stale, err)

    def load_checkpoint(self, load_fn: Callable[[Path], dict]) -> dict | None:
        """This run's newest usable checkpoint, refusing one that belongs to another run."""
        expect = {"run_key": self.run_key, "run_id": self.run_id}
        return load_checkpoint(self.client, self.uri, self.run_id, load_fn, expect)
