"""From MLflow to tidy pandas frames: one row per run, and a long table of learning curves.

Relies on the tracking schema in the README: tags env, feat, agent, seed, sweep, run_key; params
are the flattened config; each run's curve is the artifact curves/curve.csv (metric history is the
fallback). Curves are cached as Parquet, keyed by run id and the run's last update, so a second
pass over a study reads nothing from the server.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import re
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np
import pandas as pd
from mlflow import MlflowClient
from mlflow.entities import Run
from mlflow.exceptions import MlflowException

from analysis.store import open_store, quoted
from curiosity.process import alive
from curiosity.schema import (
    ALSO_IN_SWEEP_TAG,
    CHECKPOINT_TAG,
    CURVE_ARTIFACT,
    CURVE_INDEX,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    STOP_REASON_TAG,
    VOLATILE_KEYS,
    TrackingConfig,
    tracking_uri,
)

log = logging.getLogger(__name__)

RUN_ID = re.compile(r"^[0-9a-f]{32}$")
RETURN_METRIC = "ext/return_mean"  # the tables' default metric: a run whose final value is NaN is left out
# Group options on the command line map to these params (each option file sets them to its own name).
GROUP_PARAMS = {"feat": "feat.kind", "agent": "agent.name", "scale": "scale.name"}


@dataclass
class Study:
    """The runs of a sweep or an experiment, their curves, and what is wrong or missing."""

    name: str
    runs: pd.DataFrame  # one row per run: identity, status, config (config.*), final metrics
    curves: pd.DataFrame  # long: run_id, update, step, frames, time_s, metric, value
    issues: list[str] = field(default_factory=list)
    parent_run_ids: list[str] = field(default_factory=list)  # the sweeps' parent runs (none for an experiment)
    uri: str = ""
    _by_run: dict = field(default_factory=dict, repr=False)

    def finished(self) -> pd.DataFrame:
        return self.runs[self.runs.status == "FINISHED"]

    def by_run(self, metric: str, x: str = "frames") -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """run id -> (x, value) arrays of `metric`, sorted by x: split once, then every table and figure
        looks a run up instead of searching the study's curves (seconds on a 648-run study)."""
        if (metric, x) not in self._by_run:
            sel = self.curves[self.curves.metric == metric].sort_values(["run_id", x], kind="stable")
            self._by_run[metric, x] = {
                run: (g[x].to_numpy(float), g.value.to_numpy(float)) for run, g in sel.groupby("run_id", sort=False)
            }
        return self._by_run[metric, x]


def method_of(agent: str, feat: str, init_from: str | None = None) -> str:
    """What a study compares: the feature space for curiosity agents, else the agent (random, extrinsic, ...);
    a run started from another run's weights says from where (rf from 1-1)."""
    method = feat if agent == "curiosity" else agent
    if init_from and init_from != "None":
        source = init_from.split(":", 1)[1] if ":" in init_from else Path(init_from).stem[:12]
        method += f" from {source}"
    return method


def setting_of(params: dict) -> str:
    """Hash of everything but the seed and launch-only keys: runs averaged together must share it."""
    keep = {k: v for k, v in params.items() if k != "seed" and k.split(".")[0] not in VOLATILE_KEYS}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:8]


def resolve_target(client: MlflowClient, target: str) -> tuple[list[Run], str, Run | None]:
    """A parent run id, a sweep name (the `sweep` tag) or an experiment name -> (runs, name, parent run)."""
    experiments = client.search_experiments()
    ids = [e.experiment_id for e in experiments]
    if RUN_ID.match(target):
        parent = _sweep_parent(client, target)
        runs = client.search_runs(ids, f"tags.mlflow.parentRunId = '{target}'", max_results=50000)
        return runs + _shared_runs(client, ids, [target]), parent.data.tags.get("sweep", target), parent
    if ids:
        parents = client.search_runs(ids, f"tags.sweep = {quoted(target)} and tags.is_sweep = 'true'")
        if parents:
            runs = client.search_runs(ids, f"tags.sweep = {quoted(target)}", max_results=50000)
            runs += _shared_runs(client, ids, [p.info.run_id for p in parents])
            return [r for r in runs if r.data.tags.get("is_sweep") != "true"], target, parents[0]
    experiment = client.get_experiment_by_name(target)
    if experiment is not None:
        runs = client.search_runs([experiment.experiment_id], max_results=50000)
        return [r for r in runs if r.data.tags.get("is_sweep") != "true"], target, None
    sweeps = sorted({r.data.tags["sweep"] for r in client.search_runs(ids, "tags.is_sweep = 'true'")}) if ids else []
    raise SystemExit(
        f"no sweep, parent run or experiment named {target!r} in {client.tracking_uri}. "
        f"Sweeps: {', '.join(sweeps) or 'none'}. Experiments: {', '.join(e.name for e in experiments) or 'none'}"
    )


def _shared_runs(client: MlflowClient, ids: list[str], parents: list[str]) -> list[Run]:
    """Runs another sweep made that these sweeps found already finished and so count as theirs."""
    runs: list[Run] = []
    for parent in parents:
        tag = ALSO_IN_SWEEP_TAG.format(parent)
        runs += client.search_runs(ids, f"tags.`{tag}` = 'true'", max_results=50000)
    return runs


def _sweep_parent(client: MlflowClient, run_id: str) -> Run:
    """The sweep parent run `run_id` names, or a one-line SystemExit saying what it is instead."""
    try:
        run = client.get_run(run_id)
    except MlflowException:
        raise SystemExit(f"no run {run_id} in {client.tracking_uri}") from None
    tags = run.data.tags
    if tags.get("is_sweep") == "true":
        return run
    if tags.get("mlflow.parentRunId"):
        sweep = tags.get("sweep") or tags["mlflow.parentRunId"]
        raise SystemExit(f"run {run_id} is one job of sweep {sweep!r}: analyse the sweep (python -m analysis {sweep})")
    experiment = client.get_experiment(run.info.experiment_id).name
    raise SystemExit(
        f"run {run_id} is a single run, not a sweep: analyse its experiment (python -m analysis {experiment})"
    )


def count_once(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Finished runs of one (env, method, seed, setting) count once, never as extra seeds: the earliest is kept
    (of two that started at the same moment, the one that ended first, and the line says so).

    Called once the broken runs are gone (`drop_broken_runs`), so a short or NaN copy never displaces a
    complete one. The same run_key twice is one experiment recorded twice (pooled studies, a copied
    store); different run_keys for the same settings are a conflict (e.g. runs made by different code
    versions), reported.
    """
    finished = runs[runs.status == "FINISHED"]
    dropped, issues = [], []
    for (env, method, seed, _), group in finished.groupby(["env", "method", "seed", "setting"]):
        if len(group) < 2:
            continue
        group = group.sort_values(["start_time", "end_time", "run_id"])
        kept, rest = group.iloc[0], group.iloc[1:]
        dropped += list(rest.index)
        others = ", ".join(rest.run_id)
        tie = " (started at the same moment as another: the one that ended first)" * bool(
            (rest.start_time == kept.start_time).any()
        )
        if (rest.run_key == kept.run_key).all():
            issues.append(f"counted once: {env}/{method} seed {seed} has {len(group)} finished runs of run_key "
                          f"{kept.run_key}; kept {kept.run_id}{tie}, left out {others}")  # fmt: skip
        else:
            keys = ", ".join(sorted(set(group.run_key)))
            issues.append(f"conflict: {env}/{method} seed {seed} has {len(group)} finished runs of one setting "
                          f"but different run_keys ({keys}); kept the earliest, {kept.run_id}{tie}; "
                          f"left out {others}")  # fmt: skip
    return runs.drop(index=dropped), issues


def run_row(run: Run) -> dict:
    tags, params = run.data.tags, run.data.params
    agent, feat = tags.get("agent", "curiosity"), tags.get("feat", "")
    row = {
        "run_id": run.info.run_id,
        "run_name": run.info.run_name,
        "status": run.info.status,
        "env": tags.get("env", ""),
        "feat": feat,
        "agent": agent,
        "method": method_of(agent, feat, params.get("init_from")),
        "seed": int(tags.get("seed", params.get("seed", 0))),
        "scale": tags.get("scale", ""),
        "run_key": tags.get("run_key", ""),
        "sweep": tags.get("sweep", ""),
        "parent_run_id": tags.get("mlflow.parentRunId", ""),
        "shared_with": " ".join(sorted(k.split(".", 1)[1] for k in tags if k.startswith(ALSO_IN_SWEEP_TAG[:-2]))),
        "total_steps": int(float(params.get("scale.total_steps", "nan"))) if "scale.total_steps" in params else None,
        "frame_skip": int(params.get("env.frame_skip", 1)),
        "setting": setting_of(params),
        "start_time": run.info.start_time,
        "end_time": run.info.end_time,
        "error": tags.get("error", ""),
        "stop_reason": tags.get(STOP_REASON_TAG, ""),
        "lease": tags.get(LEASE_TAG, ""),
        "lease_expires": float(tags.get(LEASE_EXPIRES_TAG) or "nan"),
    }
    row |= {f"config.{k}": v for k, v in params.items()}
    row |= dict(run.data.metrics)
    return row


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
    since a download through MLflow's client costs ~80 ms a run (a minute for a 648-run study)."""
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


def expected_cells(parent: Run) -> list[dict[str, str]]:
    """The grid a sweep's parent run describes: every combination of its swept values, as param values.

    Sweeper params (env sets, sweep files) come first and the command line replaces them, as in
    Hydra. Group options map to the param they set (feat=idf -> feat.kind=idf); the env group itself
    (env=atari48) and launch-only keys are not part of a cell.
    """
    sources = list(json.loads(parent.data.tags.get("sweeper_params", "{}")).items())
    sources += [o.split("=", 1) for o in parent.data.tags.get("overrides", "").split() if "=" in o]
    axes: dict[str, list[str]] = {}
    for key, value in sources:
        key = key.lstrip("+~")
        if key == "env" or key.startswith("hydra") or key.split(".")[0] in VOLATILE_KEYS:
            continue
        axes[GROUP_PARAMS.get(key, key)] = [v.strip() for v in str(value).split(",")]
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]


def _same(param: str | None, value: str) -> bool:
    if param == value:
        return True
    if param is None:
        return False
    try:
        return float(param) == float(value)
    except ValueError:
        return param.lower() == value.lower()


def matches(row: dict, cell: dict[str, str]) -> bool:
    """Does the run (a run_row) fill this cell of a sweep's grid (param -> value)?"""
    # A random agent ignores feat (its run_key leaves it out), so any feat cell matches it.
    random = row.get("config.agent.name") == "random"
    return all(_same(row.get(f"config.{k}"), v) for k, v in cell.items() if not (random and k.startswith("feat.")))


def _sweeps_of(row: dict) -> tuple[str, ...]:
    """The parent runs a run counts for: its own, and each sweep that found it already finished."""
    return (row["parent_run_id"], *row["shared_with"].split())


def missing_cells(runs: pd.DataFrame, parents: list[Run]) -> list[str]:
    """The cells of each sweep's grid that no run of it fills."""
    issues = []
    rows = runs.to_dict("records")
    for parent in parents:
        mine = parent.info.run_id
        sweep = rows if len(parents) == 1 else [r for r in rows if mine in _sweeps_of(r)]
        missing = [c for c in expected_cells(parent) if not any(matches(r, c) for r in sweep)]
        for cell in missing:
            issues.append("missing cell (no run): " + " ".join(f"{k}={v}" for k, v in cell.items()))
    return issues


def stale(row, now: float | None = None) -> str | None:
    """Why an unfinished run is probably dead, or None while it may still be training.

    Its lease says who trains it (curiosity/tracking.py: Lease): a holder on this host whose process is
    gone is dead; elsewhere, a lease not renewed by its heartbeat (every lease_seconds / 4, on a server)
    past its expiry is. A run without a lease tag is taken at its word.
    """
    host, _, rest = row.lease.partition(":")
    if host == socket.gethostname() and rest.partition(":")[0].isdigit():
        pid = int(rest.partition(":")[0])
        return None if alive(pid) else f"its trainer, pid {pid} on this host, is gone"
    if row.lease and row.lease_expires < (now or time.time()):
        return f"lease expired {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(row.lease_expires))}"
    return None


def check(runs: pd.DataFrame) -> list[str]:
    """What a reader must know before trusting the tables: failed, stale or running cells; mixed settings."""
    issues = []
    for row in runs[runs.status != "FINISHED"].itertuples():
        dead = stale(row) if row.status == "RUNNING" else None
        if dead is not None:
            issues.append(f"stale ({dead}): probably dead; re-launch the sweep to resume it; left out: "
                          f"{row.run_name} ({row.run_id})")  # fmt: skip
            continue
        what = {"RUNNING": "still running", "FAILED": "failed", "KILLED": "killed"}.get(row.status, row.status)
        reason = f": {row.error}" if row.error else ""
        issues.append(f"{what}, left out: {row.run_name} ({row.run_id}){reason}")
    finished = runs[runs.status == "FINISHED"]
    for (env, method), group in finished.groupby(["env", "method"]):
        if group.setting.nunique() > 1:
            differ = _differing_config(group)
            issues.append(f"{env}/{method}: runs with different settings ({', '.join(differ)}) are kept apart")
    for env, group in finished.groupby("env"):
        budgets = group.groupby("method").total_steps.first()
        if budgets.nunique() > 1:
            frames = int(budgets.min()) * int(group.frame_skip.iloc[0])
            issues.append(
                f"{env}: budgets differ between methods ({', '.join(f'{m}: {b}' for m, b in budgets.items())} agent "
                f"steps): every comparison takes each method at the shortest, {frames:,} frames"
            )
    return issues


def _differing_config(group: pd.DataFrame) -> list[str]:
    cols = [c for c in group if c.startswith("config.") and c != "config.seed" and c.split(".")[1] not in VOLATILE_KEYS]
    return [c[len("config.") :] for c in cols if group[c].nunique(dropna=False) > 1]


def separate_settings(runs: pd.DataFrame) -> pd.DataFrame:
    """Never average runs whose settings differ: label each run of a method by the config values that
    differ between its runs of one env, e.g. 'rf (scale.num_envs=128)' and 'rf (scale.num_envs=2048)';
    on every env alike, so one setting has one name (and one line style) throughout."""
    runs = runs.copy()
    for method, group in runs.groupby("method"):
        keys = sorted({k for _, one_env in group.groupby("env") if one_env.setting.nunique() > 1
                       for k in _differing_config(one_env)})  # fmt: skip
        for i, row in group.iterrows() if keys else ():
            values = ", ".join(f"{k}={row['config.' + k]}" for k in keys)
            runs.loc[i, "method"] = f"{method} ({values})"
    return runs


def load_study(
    target: str | list[str], uri: str | None = None, cache: Path | None = None, filter_string: str | None = None
) -> Study:
    """All runs of one or more sweeps (parent run id or sweep name) or experiments, optionally filtered.

    With several targets (Figure 2 = the fig2 and fig2_mario sweeps) the runs are pooled; each
    sweep's grid is checked for missing cells.
    """
    uri = uri or tracking_uri(TrackingConfig())
    client = open_store(uri)
    targets = [target] if isinstance(target, str) else list(target)
    resolved = [resolve_target(client, t) for t in targets]
    found = list({run.info.run_id: run for runs, _, _ in resolved for run in runs}.values())  # targets may overlap
    name = " + ".join(n for _, n, _ in resolved)
    parents = [p for _, _, p in resolved if p is not None]
    # A cell the filter leaves out is not missing: the grid is checked against the unfiltered runs.
    issues = missing_cells(pd.DataFrame([run_row(r) for r in found], columns=None if found else list(RUN_COLUMNS)),
                           parents)  # fmt: skip
    if filter_string:
        experiments = sorted({r.info.experiment_id for r in found})
        keep = (
            {r.info.run_id for r in client.search_runs(experiments, filter_string, max_results=50000)}
            if found
            else set()
        )
        found = [r for r in found if r.info.run_id in keep]
    runs = pd.DataFrame([run_row(r) for r in found], columns=None if found else list(RUN_COLUMNS))
    issues = ([] if found else [f"no runs in {name}"]) + issues + check(runs)
    runs = separate_settings(runs)
    curves_df = load_curves(client, [r for r in found if r.info.status == "FINISHED"], cache)
    # Broken runs leave first, so that of two copies of a cell the complete one is what counts.
    runs, broken = drop_broken_runs(runs, curves_df)
    runs, duplicates = count_once(runs)
    curves_df = curves_df.dropna(subset=["value"])
    curves_df = curves_df[curves_df.run_id.isin(runs.run_id)]
    issues += broken + duplicates + silent_runs(runs, curves_df)
    return Study(name, runs, curves_df, issues, [p.info.run_id for p in parents], uri)


def silent_runs(runs: pd.DataFrame, curves: pd.DataFrame) -> list[str]:
    """The finished runs kept in the study that never finished an episode (no finite return anywhere)."""
    finished = runs[runs.status == "FINISHED"]
    heard = set(curves[curves.metric == RETURN_METRIC].run_id)
    silent = finished[~finished.run_id.isin(heard)]
    if silent.empty:
        return []
    names = ", ".join(sorted(silent.run_name))
    return [f"no episode finished, so no extrinsic return, in {len(silent)} run(s): {names}"]


def drop_broken_runs(runs: pd.DataFrame, curves: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """FINISHED runs whose curve cannot stand beside the others leave the study, each listed: a curve of
    one point (no line, no band), one that ends before the run's budget (it would cut every
    comparison's common frame grid short), or a return that ends in NaN (its final value is unknown)."""
    finite = curves.dropna(subset=["value"])
    last, points = finite.groupby("run_id").step.max(), finite.groupby("run_id").step.nunique()
    returns = curves[curves.metric == RETURN_METRIC].sort_values("step")
    tail = returns.groupby("run_id").value.agg(lambda v: bool(v.notna().any() and pd.isna(v.iloc[-1])))
    dropped, issues = [], []
    for row in runs[runs.status == "FINISHED"].itertuples():
        end, n = last.get(row.run_id), int(points.get(row.run_id, 0))
        if tail.get(row.run_id, False):
            issues.append(f"{RETURN_METRIC} ends in NaN, left out: {row.run_name} ({row.run_id})")
        elif n <= 1:
            issues.append(f"curve of {n} point{'s' * (n != 1)}, left out: {row.run_name} ({row.run_id})")
        elif row.total_steps and end < row.total_steps:
            issues.append(f"short run, left out: {row.run_name} ({row.run_id}) ends at step {int(end)} "
                          f"of its budget {row.total_steps}")  # fmt: skip
        else:
            continue
        dropped.append(row.Index)
    return runs.drop(index=dropped), issues


RUN_COLUMNS = ("run_id", "run_name", "status", "env", "feat", "agent", "method", "seed", "scale", "run_key", "sweep",
               "parent_run_id", "shared_with", "total_steps", "frame_skip", "setting", "start_time", "end_time",
               "error", "lease", "lease_expires")  # fmt: skip
