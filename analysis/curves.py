"""The learning curves of a study's runs: each run's curves/curve.csv artifact (its metric history
when there is none), read in place when local, cached as Parquet keyed by run id and last update,
so a second pass over a study reads nothing from the server."""

from __future__ import annotations

import hashlib
import logging
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pandas as pd
from mlflow import MlflowClient
from mlflow.entities import Run

from curiosity.schema import CHECKPOINT_TAG, CURVE_ARTIFACT, CURVE_INDEX

log = logging.getLogger(__name__)


def _cache_key(run: Run) -> str:
    stamp = f"{run.info.end_time or 0}-{run.data.tags.get(CHECKPOINT_TAG, '')}"
    return f"{run.info.run_id}-{hashlib.sha256(stamp.encode()).hexdigest()[:10]}.parquet"


def load_curves(client: MlflowClient, runs: list[Run], cache: Path | None) -> pd.DataFrame:
    """The runs' curves in one long frame. Cached per run, and once more as one file for this very set
    of runs (each at its last update), so that analysing the same study again reads one file, not
    one per run."""
    if not runs:
        return pd.DataFrame(columns=["run_id", *CURVE_INDEX, "metric", "value"])
    keys = "\n".join(sorted(_cache_key(r) for r in runs))
    together = cache / f"study-{hashlib.sha256(keys.encode()).hexdigest()[:16]}.parquet" if cache else None
    if together is not None and together.exists():
        return pd.read_parquet(together)
    curves = pd.concat([load_curve(client, r, cache) for r in runs], ignore_index=True)
    if together is not None:
        curves.to_parquet(together, index=False)
    return curves


def load_curve(client: MlflowClient, run: Run, cache: Path | None) -> pd.DataFrame:
    """The run's curve as a long frame (NaN points kept), from the cache, the CSV artifact, or the metric history."""
    path = cache / _cache_key(run) if cache else None
    if path is not None and path.exists():
        return pd.read_parquet(path)
    local = _local_artifact(run, CURVE_ARTIFACT)
    try:
        if local is not None and local.is_file():
            wide = pd.read_csv(local)
        else:
            with tempfile.TemporaryDirectory() as tmp:
                wide = pd.read_csv(client.download_artifacts(run.info.run_id, CURVE_ARTIFACT, tmp))
    except Exception:  # older runs, or a run killed before its first checkpoint: use the metric history
        wide = _curve_from_history(client, run)
    # The large-batch figure's x axis: optimiser steps = updates x epochs x minibatches.
    params = run.data.params
    steps_per_update = int(params.get("agent.update_epochs", 1)) * int(params.get("agent.num_minibatches", 1))
    if "update" in wide:
        wide["grad_updates"] = wide["update"] * steps_per_update
    index = [c for c in (*CURVE_INDEX, "grad_updates") if c in wide]
    long = wide.melt(id_vars=index, var_name="metric", value_name="value")
    long.insert(0, "run_id", run.info.run_id)
    if path is not None and run.info.status != "RUNNING":
        path.parent.mkdir(parents=True, exist_ok=True)
        long.to_parquet(path, index=False)
    return long


def _local_artifact(run: Run, path: str) -> Path | None:
    """Where the artifact lies when the run's artifacts are on this machine's disk: read in place,
    since a download through MLflow's client costs far more than the read (docs/analysis.md)."""
    where = urlsplit(run.info.artifact_uri or "")
    return Path(unquote(where.path)) / path if where.scheme in ("", "file") and where.path else None


def _curve_from_history(client: MlflowClient, run: Run) -> pd.DataFrame:
    points: dict[int, dict] = {}
    for key in run.data.metrics:
        for m in client.get_metric_history(run.info.run_id, key):
            points.setdefault(m.step, {"step": m.step})[key] = m.value
    wide = pd.DataFrame(sorted(points.values(), key=lambda p: p["step"]))
    if wide.empty:
        return pd.DataFrame(columns=list(CURVE_INDEX))
    wide["frames"] = wide["step"] * int(run.data.params.get("env.frame_skip", 1))
    batch = int(run.data.params.get("scale.num_envs", 1)) * int(run.data.params.get("scale.num_steps", 1))
    wide["update"] = wide["step"] // max(1, batch)
    return wide
