"""The cluster set-up, on real services started on 127.0.0.1: an MLflow tracking server on PostgreSQL
(secrets in its URI, two trainers racing for one run), a one-node SLURM cluster (submitit, and a
preempted job requeued), and a local Ray instance.

Each service starts once for the module; each test records into an experiment of its own.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from mlflow import MlflowClient

from curiosity.config import Config, TrackingConfig
from curiosity.run.saver import Saver
from curiosity.run.tracker import Tracker
from curiosity.schema import STOP_REASON_TAG
from tests.conftest import PLUMBING, ROOT, cli
from tests.servers import mlflow_server, postgres, slurm_cluster, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("cluster")]

TWO_JOBS = ["-m", "scale=smoke", "env.game=Pong", "feat=rf,idf", "progress=false"]


def runs_in(uri: str, experiment: str):
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs([exp.experiment_id]) if exp else []
    parents = [r for r in runs if r.data.tags.get("is_sweep") == "true"]
    return client, parents, [r for r in runs if r.data.tags.get("is_sweep") != "true"]


def steps_of(client, run_id, key="perf/sps"):
    return [m.step for m in client.get_metric_history(run_id, key)]


# -- a tracking server on PostgreSQL ----------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """PostgreSQL and `mlflow server` (proxied artifacts) for the module: (its URI, the artifacts folder, the
    database's URI)."""
    root = tmp_path_factory.mktemp("server")
    with postgres() as db, mlflow_server(db, root / "artifacts") as uri:
        yield uri, root / "artifacts", db


@pytest.fixture(scope="module")
def server_sweep(server, tmp_path_factory):
    """A two-job sweep on the server, launched with a password in the tracking URI (the server ignores it)."""
    uri, _, _ = server
    work = tmp_path_factory.mktemp("server-sweep")
    secret_uri = uri.replace("http://", "http://alice:s3cr3t-pw@")
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    args = [*TWO_JOBS, "hydra.launcher.n_jobs=2", "tracking=server", f"tracking.uri={secret_uri}",
            "tracking.experiment=server-sweep"]  # fmt: skip
    out = cli(args, cwd=work, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    return out, work


def test_a_sweep_on_a_tracking_server_on_postgresql_records_there_and_nowhere_else(server, server_sweep):
    uri, artifacts, _ = server
    out, work = server_sweep
    client, [parent], children = runs_in(uri, "server-sweep")
    assert len(children) == 2 and all(r.info.status == "FINISHED" for r in children)
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    assert client.list_artifacts(children[0].info.run_id, "checkpoints")  # proxied through the server
    assert list(artifacts.rglob("checkpoint-*.pt"))
    assert not list(work.rglob("mlflow.db")) and not (work / "mlruns").exists()
    assert list(work.rglob("outcome.json")) and list(work.rglob(".hydra/overrides.yaml"))
    page = f"{uri.replace('http://', 'http://alice:***@')}/#/experiments/{parent.info.experiment_id}/runs"
    assert f"dashboard: {page}" in out.stdout + out.stderr  # the sweep's line (and each job's), password masked


def test_a_save_while_the_servers_database_restarts_is_ridden_out_and_lands_once_it_is_back(server, tmp_path):
    # The server answers its health check and TEMPORARILY_UNAVAILABLE to everything else: not a real error.
    uri, _, db = server
    tracking = TrackingConfig(uri=uri, experiment="database-restart", spool_dir=str(tmp_path / "spool"))
    cfg = Config(env=None, tracking=tracking, checkpoint_minutes=0)
    curve: list[dict] = []
    state = SimpleNamespace(update=1, curve=curve, snapshot=lambda: {"update": state.update, "curve": list(curve)})
    with Tracker.open(tracking, "d" * 16, "database-restart", {}) as tracker:
        saver = Saver(tracker, state, cfg)  # type: ignore[arg-type]  # what a TrainingState gives it
        curve.append({"update": 1, "step": 128, "frames": 512, "time_s": 1.0, "perf/sps": 100.0})
        restart = threading.Thread(target=db.restart, args=(8.0,))
        restart.start()
        time.sleep(2)  # stopped by then ("immediate": as a crash), started again 8 s later
        saver.completed(final=False)
        assert saver.outage_since is not None and saver.spool.path.exists()
        restart.join()
        curve.append({"update": 2, "step": 256, "frames": 1024, "time_s": 2.0, "perf/sps": 100.0})
        state.update = 2
        saver.completed(final=True)
        assert saver.outage_since is None and not saver.spool.path.exists()
        assert steps_of(tracker.client, tracker.run_id) == [128, 256]
        tracker.finish()


def files_under(*roots: Path):
    for root in roots:
        for path in root.rglob("*"):
            if path.is_file():
                yield path


def test_a_password_in_the_tracking_uri_shows_up_nowhere(server, server_sweep, tmp_path):
    uri, _, _ = server
    out, work = server_sweep
    client, parents, children = runs_in(uri, "server-sweep")
    runs = parents + children
    leaks = [f"{r.info.run_id} {k}" for r in runs for k, v in {**r.data.params, **r.data.tags}.items() if "s3cr3t" in v]
    for child in children:
        config = Path(client.download_artifacts(child.info.run_id, "config.yaml", str(tmp_path / child.info.run_id)))
        leaks += [str(config)] if b"s3cr3t" in config.read_bytes() else []
        assert "alice:***@" in child.data.params["tracking.uri"]
    leaks += [str(p) for p in files_under(work) if b"s3cr3t" in p.read_bytes()]
    leaks += [line for line in (out.stdout + out.stderr).splitlines() if "s3cr3t" in line]
    assert not leaks, leaks


def test_the_analysis_reads_the_database_itself_and_refuses_one_without_mlflow_writing_nothing(server, server_sweep):
    import sqlalchemy

    from analysis.store import NotAStore, open_store

    _, _, db = server
    client = open_store(db)  # the server's runs, read from its database without the server
    exp = client.get_experiment_by_name("server-sweep")
    assert len(client.search_runs([exp.experiment_id])) == 3  # the parent and its two jobs
    admin = sqlalchemy.create_engine(db.rsplit("/", 1)[0] + "/postgres", isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sqlalchemy.text("CREATE DATABASE other_program"))
    other = db.rsplit("/", 1)[0] + "/other_program"
    with pytest.raises(NotAStore, match="has no MLflow tables"):
        open_store(other)
    engine = sqlalchemy.create_engine(other)
    with engine.connect() as conn:
        assert sqlalchemy.inspect(conn).get_table_names() == []  # refused, and left as it was
    engine.dispose()
    with pytest.raises(NotAStore, match=r"cannot read the database postgresql://postgres@127\.0\.0\.1:\d+/nowhere"):
        open_store(db.rsplit("/", 1)[0] + "/nowhere")
    admin.dispose()


def test_two_launches_of_one_new_run_on_a_server_one_trains_it_and_the_other_steps_back(server, tmp_path):
    uri, _, _ = server
    args = ["scale=smoke", *PLUMBING, "scale.total_steps=768", "checkpoint_minutes=0", "progress=false", "seed=5",
            "tracking=server", f"tracking.uri={uri}", "tracking.experiment=two-launches"]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env.update(MLFLOW_DISABLE_TELEMETRY="true", HYDRA_FULL_ERROR="0")
    cmd = [sys.executable, str(ROOT / "run.py"), *args]
    procs = [subprocess.Popen([*cmd, f"hydra.run.dir={tmp_path}/two/{i}"], cwd=tmp_path, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in range(2)]  # fmt: skip
    results = [(p.wait(timeout=250), p.stdout.read() + p.stderr.read()) for p in procs]
    assert sorted(code for code, _ in results) == [0, 2], results
    loser = next(err for code, err in results if code == 2)
    assert re.search(r"being trained by|created at the same moment|was taken by", loser), loser[-2000:]
    client, _, [run] = runs_in(uri, "two-launches")
    assert run.info.status == "FINISHED"
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 7)]  # each step logged once
    # Old checkpoints are deleted through the server as on SQLite: the newest and the previous stay.
    assert len(client.list_artifacts(run.info.run_id, "checkpoints")) == 2


# -- a one-node SLURM cluster ---------------------------------------------------------------------------

SLURM = ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=test", "hydra.launcher.cpus_per_task=1",
         "hydra.launcher.mem_gb=2"]  # fmt: skip


@pytest.fixture(scope="module")
def slurm():
    """slurmctld + slurmd (munge auth) for the module; the environment that reaches it."""
    with slurm_cluster() as env:
        yield env


def test_submitit_slurm_launcher_on_a_one_node_cluster(slurm, tmp_path, store):
    out = subprocess.run([sys.executable, str(ROOT / "run.py"), *TWO_JOBS, *SLURM, "hydra.launcher.timeout_min=10"],
                         cwd=tmp_path, env={**slurm, "MLFLOW_TRACKING_URI": store}, capture_output=True, text=True,
                         timeout=280)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    client, [parent], children = runs_in(store, "curiosity")
    assert len(children) == 2 and all(r.info.status == "FINISHED" for r in children)
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    logs = "".join(p.read_text() for p in tmp_path.rglob("*_log.out"))
    assert "submitit INFO" in logs  # the jobs ran under submitit's SLURM job environment


def test_a_slurm_job_of_two_tasks_trains_one_run_on_two_ranks(slurm, tmp_path, store):
    # Each task is a rank (srun's SLURM_PROCID); their rendezvous stays on the loopback interface.
    env = {**slurm, "MLFLOW_TRACKING_URI": store, "MASTER_ADDR": "127.0.0.1", "GLOO_SOCKET_IFNAME": "lo"}
    args = ["-m", "scale=smoke", "progress=false", *SLURM, "hydra.launcher.tasks_per_node=2",
            "hydra.launcher.timeout_min=10"]  # fmt: skip
    out = subprocess.run([sys.executable, str(ROOT / "run.py"), *args], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=280)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    client, [parent], [run] = runs_in(store, "curiosity")
    assert run.info.status == "FINISHED" and run.data.params["distributed.world_size"] == "2"
    assert run.data.params["distributed.envs_per_rank"] == "4"
    assert steps_of(client, run.info.run_id) == [128, 256]  # each step once: rank 0 alone logs
    assert "sweep: 1 jobs: 1 finished" in out.stdout  # one job, its outcome recorded once (by rank 0)
    logs = "".join(p.read_text() for p in tmp_path.rglob("*_log.out"))
    assert logs.count("finished Breakout-rf-s0") == 1


def test_submitit_requeues_a_preempted_slurm_job_which_resumes_from_its_checkpoint(slurm, tmp_path, store):
    sweep = tmp_path / "sweep"
    args = ["-m", "scale=smoke", *PLUMBING, "scale.total_steps=1536", "checkpoint_minutes=60", "progress=false", *SLURM,
            "hydra.launcher.timeout_min=60", f"hydra.sweep.dir={sweep}"]  # fmt: skip
    sweep_proc = subprocess.Popen([sys.executable, str(ROOT / "run.py"), *args], cwd=tmp_path, text=True,
                                  env={**slurm, "MLFLOW_TRACKING_URI": store, "HYDRA_FULL_ERROR": "0"},
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip

    def job_log():
        return "".join(p.read_text() for p in sweep.rglob("run.log"))

    try:
        wait_for(lambda: "update 3 " in job_log(), 200, "the SLURM job's third update")
        [job_id] = subprocess.run(
            ["squeue", "-h", "-o", "%i"], env=slurm, capture_output=True, text=True
        ).stdout.split()
        for sig in ("SIGTERM", "USR2"):  # a preemption, as SLURM and submitit deliver it (submitit's Job._interrupt)
            subprocess.run(["scancel", job_id, "--signal", sig], env=slurm, check=True)

        def requeued():  # SLURM holds a requeued job for about two minutes; let it start now
            state = subprocess.run(
                ["squeue", "-h", "-j", job_id, "-o", "%T"], env=slurm, capture_output=True, text=True
            )
            if state.stdout.strip() != "PENDING":
                return False
            subprocess.run(["scontrol", "update", f"JobId={job_id}", "StartTime=now"], env=slurm, check=True)
            return True

        wait_for(requeued, 60, "the requeued job")
        output = sweep_proc.communicate(timeout=200)[0]
    finally:
        sweep_proc.kill()
    assert sweep_proc.returncode == 0, output[-3000:]
    assert "sweep: 1 jobs: 1 finished" in output
    saved = int(re.search(r"saved the checkpoint of update (\d+) before stopping", job_log()).group(1))
    assert f"resumed from update {saved}" in job_log()  # the requeued job, same SLURM job id
    client, _, [run] = runs_in(store, "curiosity")
    assert run.info.status == "FINISHED" and STOP_REASON_TAG not in run.data.tags
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 13)]


# -- a local Ray instance ---------------------------------------------------------------------------------


def test_ray_launcher_local_instance(tmp_path, store):
    ray = [
        "hydra/launcher=ray",
        "+hydra.launcher.ray.init.num_cpus=1",  # one Ray worker (a whole import of torch and MLflow) runs both jobs
        "+hydra.launcher.ray.init.include_dashboard=false",
    ]
    out = cli([*TWO_JOBS, *ray], cwd=tmp_path, timeout=280)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Started a local Ray instance" in out.stdout + out.stderr
    _, [parent], children = runs_in(store, "curiosity")
    assert len(children) == 2 and all(r.info.status == "FINISHED" for r in children)
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    leftover = subprocess.run(["pgrep", "-f", "raylet"], capture_output=True, text=True).stdout.split()
    assert not leftover, "ray processes left behind"
