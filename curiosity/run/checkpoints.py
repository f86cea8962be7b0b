"""A run's checkpoints as MLflow artifacts: each upload verified and hashed, the newest two kept, the
newest usable one loaded (its hash checked, and that it belongs to the run)."""

from __future__ import annotations

import hashlib
import logging
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mlflow
from mlflow import MlflowClient
from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

from curiosity.run.errors import CheckpointError
from curiosity.schema import (
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CHECKPOINT_SHA_TAG,
    CHECKPOINT_TAG,
    PREVIOUS_CHECKPOINT_TAG,
    PREVIOUS_SHA_TAG,
)

if TYPE_CHECKING:
    from curiosity.run.tracker import Tracker

log = logging.getLogger(__name__)


def sha256(path: Path) -> str:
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
                if sha and sha256(local) != sha:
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


def save_checkpoint(tracker: Tracker, save_fn: Callable[[Path], Any], update: int) -> None:
    """Upload a new checkpoint, verify the upload, point the tags at it, then drop the one before the previous.

    The newest and the previous checkpoint are always complete uploads with recorded hashes, so a
    crash at any moment, or a checkpoint damaged later, still leaves one to resume from.
    """
    tags = tracker.client.get_run(tracker.run_id).data.tags
    name = f"{CHECKPOINT_DIR}/{CHECKPOINT_NAME.format(update)}"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / Path(name).name
        save_fn(path)
        sha, size = sha256(path), path.stat().st_size
        tracker.log_artifact(path, CHECKPOINT_DIR)
    uploaded = {a.path: a.file_size for a in tracker.client.list_artifacts(tracker.run_id, CHECKPOINT_DIR)}
    if uploaded.get(name) != size:
        raise CheckpointError(f"checkpoint {name} was uploaded incompletely ({uploaded.get(name)} of {size} bytes)")
    latest = tags.get(CHECKPOINT_TAG)
    new_tags = {CHECKPOINT_TAG: name, CHECKPOINT_SHA_TAG: sha}
    if latest and latest != name:
        new_tags |= {PREVIOUS_CHECKPOINT_TAG: latest, PREVIOUS_SHA_TAG: tags.get(CHECKPOINT_SHA_TAG, "")}
    tracker.set_tags(new_tags)
    for stale in sorted(p for p in uploaded if p not in (name, latest)):  # older ones, and orphaned uploads
        try:
            get_artifact_repository(tracker.run.info.artifact_uri, tracking_uri=tracker.uri).delete_artifacts(stale)
        except Exception as err:  # some artifact stores cannot delete; the old file just stays
            log.warning("could not delete old checkpoint %s: %s", stale, err)
