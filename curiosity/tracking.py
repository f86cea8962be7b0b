"""MLflow tracking: the store, one run per experiment identity (run_key), metrics, artifacts, checkpoints.

Embedded by default: a SQLite file in the working directory, the same default as MLflow's own, so
`mlflow ui` started there shows every run. `MLFLOW_TRACKING_URI` or `tracking.uri` points elsewhere
(a tracking server). Everything goes through an explicit MlflowClient: no fluent, process-global
active run, which would leak between jobs that share a worker process.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import logging
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import mlflow
from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunTag
from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

from curiosity.config import TrackingConfig

log = logging.getLogger(__name__)

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")  # no network here; it costs ~1 s per process
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # checkpoint and curve downloads
CHECKPOINT_TAG = "checkpoint"
PARENT_RUN_ENV = "CURIOSITY_PARENT_RUN_ID"  # set by the sweep callback: the sweep's parent run
ALWAYS_LOGGED = "perf/sps"  # present at every step: the highest step logged is read from it
CHECKPOINT_NAME = "checkpoint-{:07d}.pt"
CURVE_INDEX = ("update", "step", "frames", "time_s")  # curve-row columns that index a row rather than measure
CURVE_ARTIFACT = "curves/curve.csv"


class RunInProgress(RuntimeError):
    """The same experiment is being trained by another live process on this machine."""


def tracking_uri(cfg: TrackingConfig) -> str:
    uri = os.environ.get("MLFLOW_TRACKING_URI") or cfg.uri
    return uri or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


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
    """Create the store (once) and the experiment if needed; returns the experiment id."""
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
        return client.create_experiment(experiment, artifact_location=location)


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


def lookup_state(uri: str, experiment: str, run_key: str) -> str:
    """What a launch would do with this run_key, without creating a store, an experiment or a run."""
    db = sqlite_path(uri)
    if db is not None and not db.exists():
        return "new"
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    return "new" if exp is None else find_run(client, exp.experiment_id, run_key)[0]


class Tracker:
    """The MLflow run of one experiment identity: new, resumable (never FINISHED), or finished.

    Use as a context manager: on exit it marks the run FAILED (exception) or KILLED (Ctrl-C)
    unless finish() was called.
    """

    def __init__(
        self, cfg: TrackingConfig, run_key: str, run_name: str, tags: dict[str, str], parent_run_id: str | None = None
    ):
        self.uri = tracking_uri(cfg)
        self.run_key = run_key
        self.experiment_id = prepare_experiment(self.uri, cfg.experiment)
        self.client = MlflowClient(self.uri)
        self._exit_stack = contextlib.ExitStack()
        db = sqlite_path(self.uri)
        if db is not None:
            # One trainer per experiment identity; the kernel drops the lock if the process dies.
            lock = db.parent / "mlruns" / ".locks" / f"{run_key}.lock"
            if not self._exit_stack.enter_context(_flock(lock, blocking=False)):
                self._exit_stack.close()
                raise RunInProgress(f"run_key {run_key} is being trained by another process on this machine")
        self.state, run = find_run(self.client, self.experiment_id, run_key)
        if self.state == "resumable":
            self.client.update_run(run.info.run_id, status="RUNNING")
        elif self.state == "new":
            tags = {**tags, "run_key": run_key}
            if parent_run_id:
                tags["mlflow.parentRunId"] = parent_run_id
                tags["sweep"] = self.client.get_run(parent_run_id).data.tags.get("sweep", "")
            run = self.client.create_run(self.experiment_id, run_name=run_name, tags=tags)
        self.run_id = run.info.run_id
        self.run = run
        self._done = self.state == "finished"

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if not self._done:
                status = "KILLED" if exc_type is KeyboardInterrupt else "FAILED"
                if exc is not None:
                    self.client.set_tag(self.run_id, "error", f"{exc_type.__name__}: {exc}"[:5000])
                self.client.set_terminated(self.run_id, status)
        finally:
            self._exit_stack.close()
        return False

    def finish(self) -> None:
        self.client.set_terminated(self.run_id, "FINISHED")
        self._done = True

    # -- params, tags, metrics -------------------------------------------------------------------

    def log_params(self, params: dict) -> None:
        """Log params not yet on the run (params are immutable, and a resumed run already has them)."""
        existing = self.client.get_run(self.run_id).data.params
        items = [Param(k, str(v)[:6000]) for k, v in params.items() if k not in existing]
        for i in range(0, len(items), 100):
            self.client.log_batch(self.run_id, params=items[i : i + 100])

    def set_tags(self, tags: dict[str, str]) -> None:
        items = [RunTag(k, str(v)) for k, v in tags.items()]
        self.client.log_batch(self.run_id, tags=items)

    def log_rows(self, rows: list[dict]) -> None:
        """Each row: {'step': agent steps, metric: value, ...}; NaN values are left out."""
        now = int(time.time() * 1000)
        metrics = [
            Metric(key, float(value), now, int(row["step"]))
            for row in rows
            for key, value in row.items()
            if key not in CURVE_INDEX and not math.isnan(float(value))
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

    def save_checkpoint(self, save_fn, update: int) -> None:
        """Upload a new checkpoint file, then point the tag at it, then drop the previous file.

        The tag only ever names a complete upload, so a kill at any moment leaves a loadable checkpoint.
        """
        previous = self.client.get_run(self.run_id).data.tags.get(CHECKPOINT_TAG)
        name = CHECKPOINT_NAME.format(update)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            save_fn(path)
            self.log_artifact(path, "checkpoints")
        self.client.set_tag(self.run_id, CHECKPOINT_TAG, f"checkpoints/{name}")
        if previous and previous != f"checkpoints/{name}":
            try:
                get_artifact_repository(self.run.info.artifact_uri).delete_artifacts(previous)
            except Exception as err:  # some artifact stores cannot delete; the old file just stays
                log.warning("could not delete old checkpoint %s: %s", previous, err)

    def checkpoint_path(self, dst: str | Path) -> Path | None:
        """Download this run's latest checkpoint into `dst`; None if it has none yet."""
        return self.checkpoint_of(self.client, self.uri, self.run_id, dst)

    @staticmethod
    def checkpoint_of(client: MlflowClient, uri: str, run_id: str, dst: str | Path) -> Path | None:
        """Download any run's latest checkpoint into `dst`; None if it has none."""
        tag = client.get_run(run_id).data.tags.get(CHECKPOINT_TAG)
        if not tag:
            return None
        return Path(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path=tag, dst_path=str(dst), tracking_uri=uri))
