"""What a multirun adds to single runs: a parent MLflow run, dry runs, per-job CPU shares, a summary.

Hydra does the sweeping (BasicSweeper over `hydra.sweeper.params` and the command line) and the
launching (joblib locally, submitit for SLURM, Ray); nothing here schedules jobs. Jobs are
idempotent on their own (run_key: FINISHED skipped, interrupted resumed), so re-launching a sweep
finishes only what is missing.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from mlflow import MlflowClient
from omegaconf import DictConfig, OmegaConf

from curiosity.config import Config, ConfigError, PolicyKind, TrackingConfig
from curiosity.process import available_cores, git_sha, redact
from curiosity.run.errors import Outcome, stop_reason
from curiosity.run.store import RunState, lookup_state, prepare_experiment
from curiosity.schema import (
    GIT_SHA_TAG,
    IS_SWEEP_TAG,
    NOTE_TAG,
    OVERRIDES_TAG,
    PARENT_RUN_ENV,
    SWEEP_KEY_TAG,
    SWEEP_TAG,
    SWEEPER_PARAMS_TAG,
    dashboard,
    run_key,
    tracking_uri,
)
from curiosity.study.cores import cpu_share, is_multirun
from curiosity.study.estimate import JobCost, grid_cost, job_cost
from curiosity.study.grid import describe_sweep, each_value_composes, sweep_key, sweeper_params
from curiosity.study.validation import world_size

log = logging.getLogger(__name__)

OUTCOME_FILE = "outcome.json"
PARENT_FILE = "mlflow_parent_run_id"


def describe(cfg: Config) -> str:
    from curiosity.envs import env_label

    feat = cfg.feat.kind if cfg.agent.policy == PolicyKind.ppo else "none"
    text = f"env={env_label(cfg.env)} feat={feat} agent={cfg.agent.name} seed={cfg.seed} num_envs={cfg.scale.num_envs}"
    return text + (f" init_from={cfg.init_from}" if cfg.init_from else "")


def dry_run(cfg: Config) -> tuple[RunState, JobCost]:
    """One line: what this job is and what a real launch would do with it, and what it would cost.

    Creates nothing. A single run prints its estimate here; a sweep's is summed at its end. A sweep's
    dry run from the command line takes curiosity/study/preview.py's path instead, to the same lines.
    """
    state = lookup_state(tracking_uri(cfg.tracking), cfg.tracking.experiment, run_key(cfg))
    line, cost = dry_run_line(cfg, state)
    lines = [line]
    if not is_multirun():
        lines += grid_cost([cost], available_cores())
    # One write: parallel jobs share stdout, and print() writes the text and its newline apart.
    sys.stdout.write("".join(line + "\n" for line in lines))
    sys.stdout.flush()
    return state, cost


def dry_run_line(cfg: Config, state: RunState) -> tuple[str, JobCost]:
    """A job's dry-run line, and its cost, given what the store holds for its run_key."""
    key, uri, ranks = run_key(cfg), tracking_uri(cfg.tracking), world_size(cfg)
    cost = job_cost(cfg, uri, key, state, ranks)
    on = f" ranks={ranks}" if ranks > 1 else ""
    return f"dry-run {describe(cfg)} scale={cfg.scale.name}{on} run_key={key} state={state}", cost


def parent_run_id() -> str | None:
    """The sweep's parent run: from the launching process's environment, else from the sweep dir.

    A single run never has one, even if a stale variable was inherited from some earlier sweep's shell.
    """
    if not is_multirun():
        return None
    if os.environ.get(PARENT_RUN_ENV):
        return os.environ[PARENT_RUN_ENV]
    path = Path(HydraConfig.get().sweep.dir, PARENT_FILE)
    return path.read_text().strip() if path.exists() else None


class stop_with_the_launcher:
    """A joblib job stops as if preempted (checkpoint, `KILLED`, resumable) once its launcher is gone.

    joblib's loky workers outlive a launcher killed on its own (`kill PID`, the OOM killer, a crash):
    a job would train on unseen, holding its run's lease, and a re-launched sweep would find its cell
    busy. The worker's parent is the launcher, so a new parent means it is gone; the job then sends
    itself SIGTERM, which the trainer turns into a checkpoint and a clean stop, and once the job has
    recorded its outcome the worker exits (loky would keep it idle, with nobody to hand a result to).
    A worker whose launcher dies between its jobs exits at once: loky's own idle timeout never ends
    it, since the dead launcher holds the lock it asks for. Other launchers need no watch: SLURM and
    Ray stop their own jobs. With `parent=True`, the launcher watched is this process' parent
    whatever launched it: a job's training process watches the worker it was forked from
    (curiosity/study/isolation.py).
    """

    POLL_S = 1.0
    jobs = 0  # begun in this process: a watch between jobs ends when the next job's begins

    def __init__(self, parent: bool = False):
        self.parent = parent

    def __enter__(self):
        self.done = threading.Event()
        self.orphaned = False
        if self.parent or is_multirun() and "joblib" in str(HydraConfig.get().launcher.get("_target_", "")):
            self.launcher = os.getppid()
            type(self).jobs += 1
            threading.Thread(target=self._watch, args=(type(self).jobs,), name="launcher-watch", daemon=True).start()
        return self

    def _watch(self, job: int) -> None:
        while not self.done.wait(self.POLL_S):
            if os.getppid() != self.launcher:
                log.warning("the sweep's launcher (pid %d) is gone: this job checkpoints and stops", self.launcher)
                self.orphaned = True
                os.kill(os.getpid(), signal.SIGTERM)
                return
        while not self.parent and type(self).jobs == job:  # a worker between jobs
            if os.getppid() != self.launcher:
                os._exit(0)  # no job runs: nothing to save
            time.sleep(self.POLL_S)

    def __exit__(self, *exc) -> None:
        self.done.set()
        if self.orphaned:
            logging.shutdown()
            os._exit(128 + signal.SIGTERM)


def record_outcome(
    status: str, cfg: Config | None = None, error: BaseException | None = None, cost: JobCost | None = None
) -> None:
    """Leave this job's outcome in its output dir, where the sweep summary looks for it."""
    hc = HydraConfig.get()
    outcome: dict[str, Any] = {"job": hc.job.num, "overrides": [redact(o) for o in hc.overrides.task], "status": status}
    if cfg is not None:
        outcome |= {"cell": describe(cfg), "run_key": run_key(cfg)}
    if cost is not None:
        outcome["cost"] = cost.to_dict()
    if error is not None:
        outcome["error"] = redact(stop_reason(error))
        outcome["traceback"] = redact("".join(traceback.format_exception(error)))
    Path(hc.runtime.output_dir, OUTCOME_FILE).write_text(json.dumps(outcome, indent=1))


def scrub_hydra_files() -> None:
    """Mask credentials in the files Hydra wrote for this job (.hydra/*.yaml, the sweep's multirun.yaml).

    Hydra records every override verbatim, a `tracking.uri` with a password included.
    """
    hc = HydraConfig.get()
    paths = list(Path(hc.runtime.output_dir, hc.output_subdir or ".hydra").glob("*.yaml"))
    if is_multirun():
        paths.append(Path(hc.sweep.dir, "multirun.yaml"))
    for path in paths:
        try:
            text = path.read_text()
            if redact(text) != text:
                path.write_text(redact(text))
        except OSError:  # another job of the sweep may be rewriting multirun.yaml at this moment
            pass


def summary(outcomes: list[dict]) -> list[str]:
    """The sweep's count of its jobs' outcomes (in job order); for a dry run, what the grid would cost,
    each run once (a random baseline crossed with feats is one run)."""
    counts: dict[str, int] = {}
    for outcome in outcomes:
        counts[outcome["status"]] = counts.get(outcome["status"], 0) + 1
    lines = [f"sweep: {len(outcomes)} jobs: {', '.join(f'{n} {status}' for status, n in sorted(counts.items()))}"]
    costs = {o["run_key"]: JobCost.from_dict(o["cost"]) for o in outcomes if "cost" in o}
    return lines + (grid_cost(list(costs.values()), available_cores(), len(outcomes)) if costs else [])


class SweepCallback(Callback):
    """Before the jobs: create the store once and the sweep's parent run. After: list what failed."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            cpu_share(OmegaConf.select(config, "hydra.launcher") or OmegaConf.create(), available_cores())
        except ConfigError as err:  # before any parent run or job exists
            log.error("%s", err)
            raise SystemExit(2) from None
        if config.get("dry_run"):
            return  # creates nothing; Hydra's own check of every job still runs
        if not each_value_composes(config):
            return  # Hydra's own check of every job, next, says which and stops (bad input: run.py)
        try:
            self._create_parent(config)
        except Exception:  # Hydra would only warn; say plainly what the jobs will lack
            log.exception("could not create the sweep's MLflow parent run; the jobs will run without one")

    def _create_parent(self, config: DictConfig) -> None:
        uri = tracking_uri(TrackingConfig(**OmegaConf.to_container(config.tracking, resolve=True)))  # type: ignore[arg-type]
        experiment_id = prepare_experiment(uri, config.tracking.experiment)  # creates a fresh SQLite store once
        client = MlflowClient(uri)
        key = sweep_key(config)
        name = f"{config.hydra.job.config_name}-{key}"
        query = f"tags.{SWEEP_KEY_TAG} = '{key}' and tags.{IS_SWEEP_TAG} = 'true'"
        found = client.search_runs([experiment_id], query)
        if found:
            parent = min(found, key=lambda r: (r.info.start_time, r.info.run_id)).info.run_id
        else:
            tags = {
                IS_SWEEP_TAG: "true",
                SWEEP_TAG: name,
                SWEEP_KEY_TAG: key,
                OVERRIDES_TAG: redact(" ".join(config.hydra.overrides.task))[:5000],
                SWEEPER_PARAMS_TAG: redact(json.dumps(sweeper_params(config)))[:5000],
                GIT_SHA_TAG: git_sha(),
                NOTE_TAG: redact(describe_sweep(config)),  # the dashboard's run description
            }
            run = client.create_run(experiment_id, run_name=name, tags=tags)
            client.set_terminated(
                run.info.run_id, "FINISHED"
            )  # nothing depends on on_multirun_end, which a crash skips
            # Two launches of one sweep at once: both created a parent; the earliest is the sweep's, the other goes.
            time.sleep(0.5)
            first = min(client.search_runs([experiment_id], query), key=lambda r: (r.info.start_time, r.info.run_id))
            parent = first.info.run_id
            if parent != run.info.run_id:
                client.delete_run(run.info.run_id)
        os.environ[PARENT_RUN_ENV] = parent  # joblib, submitit and local Ray workers start after this and inherit it
        sweep_dir = Path(config.hydra.sweep.dir)  # and for hosts that do not inherit it (shared file system)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        (sweep_dir / PARENT_FILE).write_text(parent)
        log.info("sweep %s: MLflow parent run %s in %s", name, parent, uri)
        log.info("dashboard: %s", dashboard(uri, experiment_id))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        outcomes = [json.loads(p.read_text()) for p in Path(config.hydra.sweep.dir).rglob(OUTCOME_FILE)]
        outcomes.sort(key=lambda o: o["job"])
        print("\n".join(summary(outcomes)), flush=True)
        # An outage, disk-full, lost-lease or killed cell is not lost (its state is kept), but the sweep is not done.
        labels = {Outcome.FAILED: "FAILED", Outcome.OUTAGE: "STORE DOWN", Outcome.DISK_FULL: "DISK FULL",
                  Outcome.LEASE_LOST: "LEASE LOST", Outcome.RANK_LOST: "RANK LOST",
                  Outcome.KILLED: "KILLED"}  # fmt: skip
        failed = sorted((o for o in outcomes if o["status"] in labels), key=lambda o: o["job"])
        for outcome in failed:
            label = labels[outcome["status"]]
            print(f"  {label} job {outcome['job']} [{' '.join(outcome['overrides'])}]: {outcome['error']}", flush=True)
        if failed:
            raise SystemExit(
                f"{len(failed)} of {len(outcomes)} jobs did not finish: fix what their lines above say, then run "
                f"the same command again: it resumes them from their checkpoints and skips the finished ones "
                f"(each job's {OUTCOME_FILE} under {config.hydra.sweep.dir} has its traceback)"
            )
