"""From MLflow to tidy pandas frames: one row per run, and a long table of learning curves.

Relies on the run schema (curiosity/schema.py; docs/schema.md): tags env, feat, agent, seed,
sweep, run_key; params are the flattened config; each run's curve is the artifact curves/curve.csv
(analysis/curves.py reads and caches them). Which runs count, and why the others do not, is
analysis/checks.py.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from mlflow import MlflowClient
from mlflow.entities import Run
from mlflow.exceptions import MlflowException

from analysis.checks import (
    count_once,
    drop_broken_runs,
    missing_cells,
    mixed_settings,
    separate_settings,
    silent_runs,
    unequal_budgets,
    unfinished,
)
from analysis.curves import load_curves
from analysis.store import open_store, quoted
from curiosity.schema import (
    AGENT_TAG,
    ALSO_IN_SWEEP_TAG,
    ENV_TAG,
    ERROR_TAG,
    FEAT_TAG,
    IS_SWEEP_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    PARENT_TAG,
    RUN_KEY_TAG,
    SCALE_TAG,
    SEED_TAG,
    STOP_REASON_TAG,
    SWEEP_TAG,
    VOLATILE_KEYS,
    TrackingConfig,
    tracking_uri,
)

log = logging.getLogger(__name__)


RUN_ID = re.compile(r"^[0-9a-f]{32}$")


@dataclass
class Study:
    """The runs of a sweep or an experiment, their curves, and what is wrong or missing."""

    name: str
    runs: pd.DataFrame  # one row per run: identity, status, config (config.*), final metrics
    curves: pd.DataFrame  # long: run_id, update, step, frames, time_s, metric, value
    issues: list[str] = field(default_factory=list)
    parent_run_ids: list[str] = field(default_factory=list)  # the sweeps' parent runs (none for an experiment)
    uri: str = ""
    # Built once, on first use: a Study is not changed after load_study makes it.
    _by_run: dict = field(default_factory=dict, repr=False)
    _cells: dict | None = field(default=None, repr=False)
    _of_metric: dict = field(default_factory=dict, repr=False)

    def finished(self) -> pd.DataFrame:
        return self.runs[self.runs.status == "FINISHED"]

    def cell(self, env: str, method: str) -> list[str]:
        """The finished runs of one game and method, in the study's order: the tables and figures look
        each of a big study's cells up here, instead of filtering the runs by two string columns."""
        if self._cells is None:
            self._cells = self.finished().groupby(["env", "method"], sort=False).run_id.agg(list).to_dict()
        return self._cells.get((env, method), [])

    def of_metric(self, metric: str) -> pd.DataFrame:
        """The curves' points of one metric (the long frame, filtered once per metric)."""
        if metric not in self._of_metric:
            self._of_metric[metric] = self.curves[self.curves.metric == metric]
        return self._of_metric[metric]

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
        runs = client.search_runs(ids, f"tags.{PARENT_TAG} = '{target}'", max_results=50000)
        return runs + _shared_runs(client, ids, [target]), parent.data.tags.get(SWEEP_TAG, target), parent
    if ids:
        parents = client.search_runs(ids, f"tags.{SWEEP_TAG} = {quoted(target)} and tags.{IS_SWEEP_TAG} = 'true'")
        if parents:
            runs = client.search_runs(ids, f"tags.{SWEEP_TAG} = {quoted(target)}", max_results=50000)
            runs += _shared_runs(client, ids, [p.info.run_id for p in parents])
            return [r for r in runs if r.data.tags.get(IS_SWEEP_TAG) != "true"], target, parents[0]
    experiment = client.get_experiment_by_name(target)
    if experiment is not None:
        runs = client.search_runs([experiment.experiment_id], max_results=50000)
        return [r for r in runs if r.data.tags.get(IS_SWEEP_TAG) != "true"], target, None
    sweeps = (
        sorted({r.data.tags[SWEEP_TAG] for r in client.search_runs(ids, f"tags.{IS_SWEEP_TAG} = 'true'")})
        if ids
        else []
    )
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
    if tags.get(IS_SWEEP_TAG) == "true":
        return run
    if tags.get(PARENT_TAG):
        sweep = tags.get(SWEEP_TAG) or tags[PARENT_TAG]
        raise SystemExit(f"run {run_id} is one job of sweep {sweep!r}: analyse the sweep (python -m analysis {sweep})")
    experiment = client.get_experiment(run.info.experiment_id).name
    raise SystemExit(
        f"run {run_id} is a single run, not a sweep: analyse its experiment (python -m analysis {experiment})"
    )


def run_row(run: Run) -> dict:
    tags, params = run.data.tags, run.data.params
    agent, feat = tags.get(AGENT_TAG, "curiosity"), tags.get(FEAT_TAG, "")
    row = {
        "run_id": run.info.run_id,
        "run_name": run.info.run_name,
        "status": run.info.status,
        "env": tags.get(ENV_TAG, ""),
        "feat": feat,
        "agent": agent,
        "method": method_of(agent, feat, params.get("init_from")),
        "seed": int(tags.get(SEED_TAG, params.get("seed", 0))),
        "scale": tags.get(SCALE_TAG, ""),
        "run_key": tags.get(RUN_KEY_TAG, ""),
        "sweep": tags.get(SWEEP_TAG, ""),
        "parent_run_id": tags.get(PARENT_TAG, ""),
        "shared_with": " ".join(sorted(k.split(".", 1)[1] for k in tags if k.startswith(ALSO_IN_SWEEP_TAG[:-2]))),
        "total_steps": int(float(params.get("scale.total_steps", "nan"))) if "scale.total_steps" in params else None,
        "frame_skip": int(params.get("env.frame_skip", 1)),
        "setting": setting_of(params),
        "start_time": run.info.start_time,
        "end_time": run.info.end_time,
        "error": tags.get(ERROR_TAG, ""),
        "stop_reason": tags.get(STOP_REASON_TAG, ""),
        "lease": tags.get(LEASE_TAG, ""),
        "lease_expires": float(tags.get(LEASE_EXPIRES_TAG) or "nan"),
    }
    row |= {f"config.{k}": v for k, v in params.items()}
    row |= dict(run.data.metrics)
    return row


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
    missing = missing_cells(
        pd.DataFrame([run_row(r) for r in found], columns=None if found else list(RUN_COLUMNS)), parents
    )
    if filter_string:
        experiments = sorted({r.info.experiment_id for r in found})
        keep = (
            {r.info.run_id for r in client.search_runs(experiments, filter_string, max_results=50000)}
            if found
            else set()
        )
        found = [r for r in found if r.info.run_id in keep]
    runs = pd.DataFrame([run_row(r) for r in found], columns=None if found else list(RUN_COLUMNS))
    issues = [] if found else [f"no runs in {name}"]
    issues += missing + unfinished(runs) + mixed_settings(runs) + unequal_budgets(runs)
    runs = separate_settings(runs)
    curves_df = load_curves(client, [r for r in found if r.info.status == "FINISHED"], cache)
    # Broken runs leave first, so that of two copies of a cell the complete one is what counts.
    runs, broken = drop_broken_runs(runs, curves_df)
    runs, duplicates = count_once(runs)
    curves_df = curves_df.dropna(subset=["value"])
    curves_df = curves_df[curves_df.run_id.isin(runs.run_id)]
    issues += broken + duplicates + silent_runs(runs, curves_df)
    return Study(name, runs, curves_df, issues, [p.info.run_id for p in parents], uri)


RUN_COLUMNS = ("run_id", "run_name", "status", "env", "feat", "agent", "method", "seed", "scale", "run_key", "sweep",
               "parent_run_id", "shared_with", "total_steps", "frame_skip", "setting", "start_time", "end_time",
               "error", "lease", "lease_expires")  # fmt: skip
