"""Services the integration tests start for themselves on 127.0.0.1 and stop afterwards.

PostgreSQL, an MLflow tracking server and a one-node SLURM cluster (with munge). The Debian
packages come from `bash install.sh --services`. Where they are missing the tests skip, except
under CI=true, where a missing service is a failure.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest


def require(*binaries: str) -> None:
    missing = [b for b in binaries if not (shutil.which(b) or Path(b).exists())]
    if missing:
        message = f"missing {', '.join(missing)}: run `bash install.sh --services` (as root)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message)
        pytest.skip(message)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(check, timeout: float, what: str) -> None:
    """Poll check() until it is true; connection errors mean 'not yet', a RuntimeError means 'never'."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            if check():
                return
        except RuntimeError:
            raise
        except Exception:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"{what} did not come up within {timeout:.0f} s")


def pg_bin(name: str) -> str:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else name


@contextlib.contextmanager
def postgres():
    """A throw-away PostgreSQL cluster on 127.0.0.1; yields its SQLAlchemy URI (database 'mlflow')."""
    require(pg_bin("initdb"), pg_bin("pg_ctl"), "runuser")
    root = Path(tempfile.mkdtemp(prefix="curiosity-pg-"))
    shutil.chown(root, "postgres", "postgres")
    port = free_port()
    as_pg = ["runuser", "-u", "postgres", "--"]

    def run(*cmd):
        subprocess.run([*as_pg, *cmd], check=True, capture_output=True, text=True, timeout=120)

    try:
        run(pg_bin("initdb"), "-D", str(root / "data"), "--auth=trust", "-U", "postgres")
        opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1"
        run(pg_bin("pg_ctl"), "-D", str(root / "data"), "-o", opts, "-l", str(root / "log"), "-w", "start")
        run(pg_bin("createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "mlflow")
        yield f"postgresql://postgres@127.0.0.1:{port}/mlflow"
    finally:
        with contextlib.suppress(Exception):
            run(pg_bin("pg_ctl"), "-D", str(root / "data"), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


@contextlib.contextmanager
def mlflow_server(backend_uri: str, artifacts: Path, port: int | None = None, stop: int = signal.SIGTERM):
    """`mlflow server` on 127.0.0.1 (on `port`, to restart one) with proxied artifacts; yields its http URI.

    Stopped with `stop` at the end: SIGTERM lets it finish what it serves, SIGKILL is a crash."""
    port = port or free_port()
    mlflow = Path(sys.executable).with_name("mlflow")
    cmd = [str(mlflow), "server", "--backend-store-uri", backend_uri, "--serve-artifacts"]
    # One uvicorn worker: it serves concurrent requests (the trainer's heartbeat beside its logging, two
    # trainers racing) in its thread pool, and each further worker is one more whole MLflow import.
    cmd += ["--artifacts-destination", str(artifacts), "--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    log = open(artifacts.parent / "mlflow-server.log", "a")
    # MLflow 3's server also starts four huey job consumers, each a whole MLflow import (270 MB), for
    # server-side jobs these tests never submit: on two cores they slowed every start and restart.
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    uri = f"http://127.0.0.1:{port}"

    def healthy():
        if proc.poll() is not None:
            raise RuntimeError(f"mlflow server exited:\n{(artifacts.parent / 'mlflow-server.log').read_text()[-3000:]}")
        return urllib.request.urlopen(f"{uri}/health", timeout=2).status == 200

    try:
        wait_for(healthy, 120, "mlflow server")
        yield uri
    finally:
        os.killpg(proc.pid, stop)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()


SLURM_CONF = """\
ClusterName=curiosity-test
SlurmctldHost={host}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=8000 State=UNKNOWN
PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


@contextlib.contextmanager
def slurm_cluster():
    """A one-node SLURM cluster (slurmctld + slurmd, munge auth); yields the environment to reach it."""
    require("slurmctld", "slurmd", "sbatch", "munged", "munge", "runuser")
    if os.geteuid() != 0:
        pytest.skip("a SLURM cluster needs root to start here")
    started_munge = None
    if subprocess.run(["munge", "-n"], capture_output=True).returncode != 0:
        Path("/run/munge").mkdir(parents=True, exist_ok=True)
        shutil.chown("/run/munge", "munge", "munge")
        subprocess.run(["runuser", "-u", "munge", "--", "munged"], check=True, capture_output=True)
        started_munge = Path("/run/munge/munged.pid")
    root = Path(tempfile.mkdtemp(prefix="curiosity-slurm-"))
    (root / "state").mkdir()
    (root / "spool").mkdir()
    host = socket.gethostname().split(".")[0]
    conf = root / "slurm.conf"
    conf.write_text(
        SLURM_CONF.format(host=host, root=root, ctld_port=free_port(), d_port=free_port(), cpus=os.cpu_count())
    )
    env = {**os.environ, "SLURM_CONF": str(conf)}
    try:
        subprocess.run(["slurmctld", "-c"], env=env, check=True, capture_output=True, timeout=30)
        subprocess.run(["slurmd"], env=env, check=True, capture_output=True, timeout=30)

        def idle():
            out = subprocess.run(["sinfo", "-h", "-o", "%t"], env=env, capture_output=True, text=True).stdout
            return out.strip() == "idle"

        wait_for(idle, 60, "the SLURM node")
        yield env
    finally:
        subprocess.run(["scancel", "--full", "-u", "root"], env=env, capture_output=True)
        for pid_file in ("slurmd.pid", "slurmctld.pid"):
            with contextlib.suppress(Exception):
                os.kill(int((root / pid_file).read_text()), signal.SIGTERM)
        time.sleep(1)
        if started_munge is not None:
            with contextlib.suppress(Exception):
                os.kill(int(started_munge.read_text()), signal.SIGTERM)
        shutil.rmtree(root, ignore_errors=True)
