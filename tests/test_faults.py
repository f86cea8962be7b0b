"""Faults a cluster produces, each injected for real: a NaN, a crashed env, a damaged checkpoint,
SIGTERM and SIGINT, a second trainer, a tracking server that goes down, and input that cannot train.
(A password in the tracking URI, two trainers on a server and a preempted SLURM job: test_cluster.py.)"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import json
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from mlflow import MlflowClient

from curiosity.config import ConfigError
from curiosity.envs import families
from curiosity.run.checkpoints import load_checkpoint
from curiosity.run.errors import CheckpointError, Diverged, Preempted, RunInProgress, StopSignals
from curiosity.run.lease import Lease
from curiosity.run.trainer import train
from curiosity.schema import (
    CHECKPOINT_SHA_TAG,
    CHECKPOINT_TAG,
    ERROR_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    PREVIOUS_CHECKPOINT_TAG,
    STOP_REASON_TAG,
)
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, ROOT, cli, copy_of_new_store
from tests.fault_envs import FaultyAtariConfig
from tests.services import free_port, mlflow_server, wait_for

pytestmark = pytest.mark.slow


@pytest.fixture
def faulty(monkeypatch, compose_cfg):
    """faulty(**env_fields, overrides=[...]) -> a smoke config on the fault-injecting Atari family."""
    monkeypatch.setitem(families(), "faulty_atari", "tests.fault_envs")

    def make(overrides=(), **fields):
        cfg = validate(compose_cfg(["scale=smoke", "env_workers=0", "threads=1", "env.game=Pong", *overrides]))
        return dataclasses.replace(cfg, env=FaultyAtariConfig(game="Pong", **fields))

    return make


def only_run(store, experiment="curiosity"):
    client = MlflowClient(store)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs([exp.experiment_id]) if exp else []
    assert len(runs) == 1, runs
    return client, runs[0]


def steps_of(client, run_id, key="perf/sps"):
    return [m.step for m in client.get_metric_history(run_id, key)]


def update_of(tag: str) -> int:
    return int(re.search(r"checkpoint-(\d+)\.pt", tag).group(1))


def artifact_file(run, tag: str) -> Path:
    return Path(run.info.artifact_uri.removeprefix("file://")) / tag


# -- divergence ------------------------------------------------------------------------------------


def test_a_nan_reward_stops_the_run_failed_at_that_update_with_the_last_good_checkpoint(faulty, store):
    # 4 envs x 32 steps an update (PLUMBING): the reward turns NaN on each env's 73rd step, inside update 3.
    cfg = faulty(
        ["agent=ext_int", *PLUMBING, "scale.total_steps=768", "scale.obs_norm_steps=30", "checkpoint_minutes=60"],
        nan_after=72,
    )
    with pytest.raises(Diverged, match=r"diverged at update 3: int/reward_mean=nan|diverged at update 3: .*loss/"):
        train(cfg)
    client, run = only_run(store)
    assert run.info.status == "FAILED"
    assert "diverged at update 3" in run.data.tags[ERROR_TAG] and "nan" in run.data.tags[ERROR_TAG]
    # The only checkpoint is the one saved on the way out: update 2, the last good one.
    assert update_of(run.data.tags[CHECKPOINT_TAG]) == 2
    assert steps_of(client, run.info.run_id) == [128, 256]
    state = torch.load(artifact_file(run, run.data.tags[CHECKPOINT_TAG]), weights_only=True)
    assert all(torch.isfinite(v).all() for v in state["agent"].values() if v.is_floating_point())


def test_nan_metrics_are_logged_as_nan(tmp_path, store):
    from curiosity.config import TrackingConfig
    from curiosity.run.tracker import Tracker

    with Tracker.open(TrackingConfig(), "k" * 16, "nan", {}) as tracker:
        tracker.log_rows([{"step": 1, "ppo/explained_variance": float("nan"), "perf/sps": 1.0}])
        tracker.finish()
    client, run = only_run(store)
    [metric] = client.get_metric_history(run.info.run_id, "ppo/explained_variance")
    assert metric.step == 1 and metric.value != metric.value  # NaN


@pytest.mark.parametrize(
    "override,match",
    [
        ("agent.int_coeff=nan", r"agent.int_coeff=nan must be a finite number"),
        ("agent.lr=0", r"agent.lr=0.0 must be in \(0, inf\]"),
        ("feat.dim=0", r"feat.dim=0 must be a positive integer"),
        ("scale.obs_norm_steps=0", r"scale.obs_norm_steps=0 must be >= 1"),
        ("seed=-1", r"seed=-1 must be >= 0"),
        ("threads=-1", r"threads=-1; valid: 0"),
        ("env_workers=-2", r"env_workers=-2; valid: -1"),
        ("device=cuda:99", r"device=cuda:99 but this machine has \d+ CUDA device\(s\); valid: auto, cpu"),
        ("device=tpu", r"device='tpu'; valid: auto, cpu, cuda"),
        ("tracking.uri=ftp://host/store", r"tracking.uri has an unknown scheme 'ftp'; valid: sqlite://, http://"),
        ("init_from=/nowhere/ckpt.pt", r"init_from='/nowhere/ckpt.pt': no such checkpoint file"),
        (
            "scale.num_envs=4000000 scale.total_steps=64000000",
            r"scale.num_envs=4000000 x scale.num_steps=16 needs at least \d+\.\d GiB",
        ),
    ],
)
def test_input_that_cannot_train_fails_in_validation(compose_cfg, override, match):
    with pytest.raises(ConfigError, match=match):
        validate(compose_cfg(["scale=smoke", *override.split()]))


def test_bad_input_leaves_nothing_in_the_store(tmp_path, store, compose_cfg):
    out = cli(["scale=smoke", "agent.int_coeff=nan"], cwd=tmp_path)
    assert out.returncode == 2 and "agent.int_coeff=nan must be a finite number" in out.stdout + out.stderr
    assert "Traceback" not in out.stdout + out.stderr
    # A run id that is not in the store: refused before the run would be created.
    with pytest.raises(ConfigError, match="no such run in the store"):
        train(validate(compose_cfg(["scale=smoke", "env_workers=0", "init_from=" + "ab" * 16])))
    sweep = cli(["-m", "scale=smoke", "seed=0,1", "hydra.launcher.n_jobs=0"], cwd=tmp_path)
    assert sweep.returncode != 0 and "hydra.launcher.n_jobs=0; valid: a positive count" in sweep.stdout + sweep.stderr
    client = MlflowClient(store)
    exp = client.get_experiment_by_name("curiosity")
    assert exp is None or client.search_runs([exp.experiment_id]) == []


COMPOSE_LAST_LINE = "bad input: the command line does not compose (above); nothing was started"


def test_a_command_line_that_does_not_compose_exits_2_and_creates_nothing(tmp_path, empty_store, compose_cfg):
    cases = {
        ("feat=nope",): "Could not find 'feat/nope'",  # an unknown option: Hydra lists the valid ones
        ("feat.dim=abc",): "could not be converted to Integer",
        ("-cd", str(ROOT / "sweeps"), "-cn", "nope"): "Cannot find primary config 'nope'",
        ("-m", "scale=smoke", "feat=rf,nope"): "Could not find 'feat/nope'",  # one bad value of a sweep
    }
    for args, says in cases.items():
        out = cli(list(args), cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr[-2000:])
        assert says in out.stderr and out.stderr.strip().splitlines()[-1] == COMPOSE_LAST_LINE, out.stderr[-2000:]
        assert "Traceback" not in out.stdout + out.stderr
    # A run to start from, named in a store that does not exist yet: refused without creating it.
    with pytest.raises(ConfigError, match="no such run: the store .* does not exist yet"):
        train(validate(compose_cfg(["scale=smoke", "env_workers=0", "init_from=" + "ab" * 16])))
    assert not (tmp_path / "mlflow.db").exists()


@contextlib.contextmanager
def small_disk(path: Path, size: str):
    """A tmpfs of `size` at `path` (a real full disk: writes past it fail with ENOSPC); unmounted afterwards."""
    path.mkdir()
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if mount.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root, as in CI): {mount.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_a_full_disk_stops_in_one_line_with_the_last_checkpoint_kept_and_resumes_once_there_is_space(
    tmp_path, new_store_file, monkeypatch
):
    # 100 MB holds the store and one smoke checkpoint (65 MB), not two: the save of update 2 fails.
    with small_disk(tmp_path / "disk", "100M") as disk:
        uri = copy_of_new_store(new_store_file, disk)
        monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
        args = ["scale=smoke", *PLUMBING, "scale.total_steps=384", "progress=false"]
        out = cli(args, cwd=disk)
        text = out.stdout + out.stderr
        assert out.returncode == 74, text[-3000:]
        assert "Traceback" not in text and "Error executing job" not in text
        assert (
            out.stdout.strip()
            .splitlines()[-1]
            .endswith(  # the log's last line (Hydra logs to stdout)
                "disk full: could not save the checkpoint of update 2 ([Errno 28] No space left on device); the "
                "checkpoint of update 1 is kept: free space and run the same command again, it resumes from there"
            )
        ), text[-2000:]
        client, run = only_run(uri)
        assert run.info.status == "KILLED" and run.data.tags[STOP_REASON_TAG].startswith("disk full: ")

        subprocess.run(["mount", "-o", "remount,size=400M", str(disk)], check=True)  # space again
        again = cli(args, cwd=disk)
        assert again.returncode == 0, again.stderr[-3000:]
        assert "resumed from update 1" in again.stdout
        client, run = only_run(uri)
        assert run.info.status == "FINISHED" and STOP_REASON_TAG not in run.data.tags
        assert [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")] == [128, 256, 384]


# -- crashes and damaged checkpoints -----------------------------------------------------------------


def crashed_run(faulty, tmp_path, checkpoint_minutes, seed=0):
    """A run whose env crashes in update 3 (4 envs x 32 steps); returns (its config, the crash switch)."""
    switch = tmp_path / f"crash-{seed}"
    switch.touch()
    # obs_norm_steps below crash_after: the observation statistics' env (stepped before the run exists) survives.
    cfg = faulty([*PLUMBING, "scale.total_steps=640", "scale.obs_norm_steps=30",
                  f"checkpoint_minutes={checkpoint_minutes}", f"seed={seed}"],
                 crash_after=72, crash_file=str(switch))  # fmt: skip
    with pytest.raises(RuntimeError, match="injected env crash"):
        train(cfg)
    return cfg, switch


def test_a_crash_saves_the_last_update_and_a_later_finish_clears_the_error(faulty, store, tmp_path):
    cfg, switch = crashed_run(faulty, tmp_path, checkpoint_minutes=60)
    client, run = only_run(store)
    assert run.info.status == "FAILED" and "injected env crash" in run.data.tags[ERROR_TAG]
    assert update_of(run.data.tags[CHECKPOINT_TAG]) == 2  # saved on the way out, not by the 60-minute timer
    switch.unlink()
    assert train(cfg) == "finished"
    client, after = only_run(store)
    assert after.info.run_id == run.info.run_id and after.info.status == "FINISHED"
    assert ERROR_TAG not in after.data.tags and STOP_REASON_TAG not in after.data.tags
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 6)]


def test_a_damaged_latest_checkpoint_falls_back_to_the_previous_one(faulty, store, tmp_path, caplog):
    caplog.set_level(logging.INFO)
    cfg, switch = crashed_run(faulty, tmp_path, checkpoint_minutes=0)
    client, run = only_run(store)
    latest, previous = run.data.tags[CHECKPOINT_TAG], run.data.tags[PREVIOUS_CHECKPOINT_TAG]
    assert (update_of(latest), update_of(previous)) == (2, 1)
    assert sorted(a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")) == [previous, latest]
    path = artifact_file(run, latest)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a crash mid-write, or a bad disk
    switch.unlink()
    assert train(cfg) == "finished"
    assert re.search(r"checkpoint checkpoints/checkpoint-0000002.pt of run \w+ is unusable \(.*sha256", caplog.text)
    assert "resumed from update 1" in caplog.text
    _, after = only_run(store)
    assert after.info.status == "FINISHED" and update_of(after.data.tags[CHECKPOINT_TAG]) == 5


def test_no_usable_checkpoint_is_a_one_line_error_and_a_foreign_one_is_refused(faulty, store, tmp_path):
    crashed_run(faulty, tmp_path, checkpoint_minutes=0, seed=0)
    crashed_run(faulty, tmp_path, checkpoint_minutes=0, seed=1)
    client = MlflowClient(store)
    a, b = sorted(client.search_runs([client.get_experiment_by_name("curiosity").experiment_id]),
                  key=lambda r: r.data.tags["seed"])  # fmt: skip
    # Another run's checkpoint put in place of b's newest (as a store without hashes would let pass).
    artifact_file(b, b.data.tags[CHECKPOINT_TAG]).write_bytes(
        artifact_file(a, a.data.tags[CHECKPOINT_TAG]).read_bytes()
    )
    client.delete_tag(b.info.run_id, CHECKPOINT_SHA_TAG)
    expect = {"run_key": b.data.tags["run_key"], "run_id": b.info.run_id}
    uri = store

    def load(path):
        return torch.load(path, weights_only=True)

    state = load_checkpoint(client, uri, b.info.run_id, load, expect)
    assert state["update"] == 1 and state["run_id"] == b.info.run_id  # the previous, its own
    # Both damaged: a clear error, no raw torch advice.
    artifact_file(b, b.data.tags[PREVIOUS_CHECKPOINT_TAG]).write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"no usable checkpoint for run \w+ .*mlflow runs delete") as err:
        load_checkpoint(client, uri, b.info.run_id, load, expect)
    assert "weights_only=False" not in str(err.value) and "\n" not in str(err.value)


# -- preemption ------------------------------------------------------------------------------------


@pytest.mark.parametrize("signum,stop", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Preempted)])
def test_a_signal_whose_exception_a_finaliser_swallowed_still_stops_the_loop(signum, stop):
    # Python raises a signal's exception wherever the main thread is; inside a finaliser it is printed
    # as "Exception ignored" and lost, and the run trained on to its end and exited 0 (seen twice under
    # load before this check). The loop asks StopSignals.check() after every update.
    class Finaliser:
        def __del__(self):
            os.kill(os.getpid(), signum)
            for _ in range(10_000):  # the handler runs here, between bytecodes: its exception is lost
                pass

    with StopSignals() as signals:
        Finaliser()  # collected at once: its __del__ runs
        with pytest.raises(stop):
            signals.check()
    assert signal.getsignal(signum) in (signal.default_int_handler, signal.SIG_DFL)  # restored


@pytest.mark.parametrize("signum,code,reason", [(signal.SIGTERM, 143, "SIGTERM: preempted"),
                                                (signal.SIGINT, 130, "SIGINT (Ctrl-C): interrupted")])  # fmt: skip
def test_a_signal_checkpoints_within_seconds_and_the_rerun_resumes(tmp_path, store, signum, code, reason):
    # No timed checkpoint within the test: the only one is what the signal makes the run write.
    # 24 updates, so that the run is still training when the test (one of several processes on its
    # worker's core) sees update 3; env workers, which get the signal too, as with a scheduler
    args = [
        "scale=smoke",
        *PLUMBING,
        "scale.total_steps=3072",
        "checkpoint_minutes=60",
        "progress=false",
        "env_workers=2",
    ]
    proc = cli(args, cwd=tmp_path, background=True)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        logs = glob.glob(str(tmp_path / "outputs" / "*" / "run.log"))
        if logs and re.search(r"update 3 ", Path(logs[0]).read_text()):
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before the signal could be sent"
    os.killpg(proc.pid, signum)  # as a scheduler or a terminal does: the whole process group
    sent = time.time()
    assert proc.wait(timeout=60) == code
    assert time.time() - sent < 20
    client, run = only_run(store)
    assert run.info.status == "KILLED" and run.data.tags[STOP_REASON_TAG].startswith(reason)
    # The last line says it in the tag's own words (not an empty "[ERROR] - " for Ctrl-C).
    last = Path(logs[0]).read_text().strip().splitlines()[-1]
    assert last.endswith(f"[ERROR] - {run.data.tags[STOP_REASON_TAG]}"), last
    saved = update_of(run.data.tags[CHECKPOINT_TAG])
    assert 3 <= saved < 24
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, saved + 1)]  # the buffered metrics too
    assert not {LEASE_TAG, LEASE_EXPIRES_TAG} & set(run.data.tags)  # released: a requeued job need not wait

    out = cli(args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resumed from update {saved}" in out.stdout + out.stderr
    client, after = only_run(store)
    assert after.info.status == "FINISHED" and STOP_REASON_TAG not in after.data.tags
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 25)]


# -- one trainer per run ----------------------------------------------------------------------------


def test_a_live_lease_is_respected_and_a_dead_one_is_not(store):
    client = MlflowClient(store)
    run_id = client.create_run(client.create_experiment("leases")).info.run_id
    lease = Lease(client, run_id, seconds=60)
    future, past = f"{time.time() + 60:.3f}", f"{time.time() - 1:.3f}"
    live_elsewhere = {LEASE_TAG: "node-7:4242:abcd1234", LEASE_EXPIRES_TAG: future}
    with pytest.raises(RunInProgress, match="being trained by node-7:4242:abcd1234"):
        lease.check_free(live_elsewhere)
    lease.check_free({**live_elsewhere, LEASE_EXPIRES_TAG: past})  # silent for too long: dead
    here = socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lease.check_free({LEASE_TAG: f"{here}:{dead.pid}:abcd1234", LEASE_EXPIRES_TAG: future})  # gone from this host
    with pytest.raises(RunInProgress):
        lease.check_free({LEASE_TAG: f"{here}:{os.getppid()}:abcd1234", LEASE_EXPIRES_TAG: future})
    # A holder whose lease another launch took over learns it from its next heartbeat.
    held = Lease(client, run_id, seconds=0.4)
    held.acquire()
    client.set_tag(run_id, LEASE_TAG, "node-7:4242:abcd1234")
    wait_for(lambda: held.lost is not None, 10, "the heartbeat to notice")
    assert held.lost == f"lost the lease of run {run_id}: it was taken over by node-7:4242:abcd1234"
    held.release()
    assert client.get_run(run_id).data.tags[LEASE_TAG] == "node-7:4242:abcd1234"  # not its to remove


def test_two_launches_of_one_sweep_share_its_parent_run_and_not_an_output_directory(tmp_path, empty_store):
    # The launches race for the parent run and the output dir, not their launcher's.
    args = ["-m", "scale=smoke", "scale.total_steps=128", "progress=false", "hydra/launcher=basic"]
    procs = [cli(args, cwd=tmp_path, background=True) for _ in range(2)]
    codes = [p.wait(timeout=300) for p in procs]
    assert codes == [0, 0], [log.read_text()[-2000:] for log in tmp_path.rglob("*.log")]
    sweep_dirs = sorted((tmp_path / "multirun").glob("*/*"))
    assert len(sweep_dirs) == 2  # Hydra's default names (to the second) would have given both the same one
    parents = {(d / "mlflow_parent_run_id").read_text() for d in sweep_dirs}
    client = MlflowClient(empty_store)
    exp = client.get_experiment_by_name("curiosity").experiment_id
    [parent] = client.search_runs([exp], "tags.is_sweep = 'true'")  # the other launch's parent was deleted
    assert parents == {parent.info.run_id}
    [child] = client.search_runs([exp], "tags.run_key != ''")
    assert child.info.status == "FINISHED" and child.data.tags["mlflow.parentRunId"] == parent.info.run_id
    assert sorted(json.loads(o.read_text())["status"] for o in tmp_path.rglob("outcome.json"))[-1] == "finished"


# -- a tracking outage: the server is killed mid-run -----------------------------------------------


@pytest.fixture
def outage(tmp_path, monkeypatch, new_store_file):
    """A restartable `mlflow server` (same port, same store) and the args of a 16-update smoke run on it."""
    shutil.copyfile(new_store_file, tmp_path / "server.db")  # the server need not migrate a new file first
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    # MLflow's own retries would take minutes against a dead server; the outage handling starts after them.
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    port, backend, artifacts = free_port(), f"sqlite:///{tmp_path / 'server.db'}", tmp_path / "artifacts"
    args = ["scale=smoke", *PLUMBING, "scale.total_steps=2048", "checkpoint_minutes=0", "progress=false",
            "tracking=server", f"tracking.uri=http://127.0.0.1:{port}",
            f"tracking.spool_dir={tmp_path / 'spool'}"]  # fmt: skip

    def server():  # killed, as a crash or a lost host ends it: no request it was serving is answered
        return mlflow_server(backend, artifacts, port, stop=signal.SIGKILL)

    return server, args, tmp_path / "spool"


def checkpointed_run(uri):
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name("curiosity")
    runs = client.search_runs([exp.experiment_id]) if exp else []
    return runs[0] if runs and CHECKPOINT_TAG in runs[0].data.tags else None


def log_of(tmp_path) -> str:
    logs = glob.glob(str(tmp_path / "outputs" / "*" / "run.log"))
    return Path(logs[0]).read_text() if logs else ""


def test_a_short_tracking_outage_is_ridden_out_and_the_buffered_metrics_keep_their_steps(tmp_path, outage):
    server, args, spool = outage
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    # The server is down: training goes on past several updates, checkpointing locally.
    wait_for(lambda: "tracking store is unreachable" in log_of(tmp_path), 120, "the outage warning")
    down_at = max(int(u) for u in re.findall(r"update (\d+) ", log_of(tmp_path)))
    wait_for(lambda: proc.poll() is not None or f"update {down_at + 3} " in log_of(tmp_path), 120, "training on")
    assert proc.poll() is None  # still running: an outage shorter than tracking.outage_minutes does not stop it
    assert list(spool.glob("*.pt"))
    with server() as uri:
        assert proc.wait(timeout=300) == 0, log_of(tmp_path)[-3000:]
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]  # each step once, in order
        assert "the tracking store is back" in log_of(tmp_path)
        assert not list(spool.glob("*.pt"))  # the local checkpoint is gone once the store has a newer one


def test_a_long_outage_stops_with_a_local_checkpoint_and_the_rerun_resumes_from_it(tmp_path, outage):
    server, args, spool = outage
    args = [*args, "tracking.outage_minutes=0.05"]  # 3 s
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    assert proc.wait(timeout=120) == 75, log_of(tmp_path)[-3000:]  # EX_TEMPFAIL: try again later
    assert re.search(r"unreachable for 0.05 min .*checkpointed in .*spool", log_of(tmp_path))
    [local] = spool.glob("*.pt")
    held = torch.load(local, weights_only=True)["update"]
    with server() as uri:
        stored = update_of(checkpointed_run(uri).data.tags[CHECKPOINT_TAG])
        assert held > stored  # the updates trained during the outage are not lost
        out = cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-3000:]
        assert f"resuming from the local checkpoint {local} (update {held})" in out.stdout + out.stderr
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]
        assert not local.exists()


def test_a_store_silent_past_the_lease_stops_the_run_with_its_state_kept_locally(tmp_path, outage):
    server, args, spool = outage
    args = [*args, "tracking.lease_seconds=4"]  # renewed every second; not renewed for 4 s: lost
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    # The server is down past the lease: a re-launch could take the run over, so this launch stops.
    assert proc.wait(timeout=120) == 4, log_of(tmp_path)[-3000:]
    last = log_of(tmp_path).strip().splitlines()[-1]
    assert re.search(r"lost the lease of run \w+: the store has not answered for \d+ s, past "
                     r"tracking.lease_seconds=4, .*update \d+ is checkpointed in .*spool", last), last  # fmt: skip
    [local] = spool.glob("*.pt")
    held = torch.load(local, weights_only=True)["update"]
    with server() as uri:
        client, run = only_run(uri)
        assert run.info.status == "RUNNING" and STOP_REASON_TAG not in run.data.tags  # nothing written to it
        assert held > update_of(run.data.tags[CHECKPOINT_TAG])  # the updates trained meanwhile are kept
        out = cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-3000:]
        assert f"resuming from the local checkpoint {local} (update {held})" in out.stdout
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]


def test_a_store_that_is_down_at_launch_starts_nothing_and_exits_75(tmp_path, outage):
    _, args, spool = outage  # the server is never started
    out = cli(args, cwd=tmp_path, timeout=120)
    assert out.returncode == 75, out.stderr[-3000:]
    message = r"the tracking store http://127.0.0.1:\d+ is unreachable .*nothing was started"
    assert re.search(message, out.stdout + out.stderr)
    assert not spool.exists()
