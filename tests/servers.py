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
import threading
import time
import urllib.request
from collections.abc import Callable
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


class DatabaseUri(str):
    """A running database's SQLAlchemy URI; `restart(down_s)` stops it as a crash does and starts it again."""

    restart: Callable[[float], None]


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
        uri = DatabaseUri(f"postgresql://postgres@127.0.0.1:{port}/mlflow")

        def restart(down_s: float) -> None:
            run(pg_bin("pg_ctl"), "-D", str(root / "data"), "-m", "immediate", "-w", "stop")  # no shutdown checkpoint
            time.sleep(down_s)
            run(pg_bin("pg_ctl"), "-D", str(root / "data"), "-o", opts, "-l", str(root / "log"), "-w", "start")

        uri.restart = restart
        yield uri
    finally:
        with contextlib.suppress(Exception):
            run(pg_bin("pg_ctl"), "-D", str(root / "data"), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


class ServerUri(str):
    """A running server's http URI; `pgid` is its process group, for a test to stop (SIGSTOP) or kill."""

    pgid: int


@contextlib.contextmanager
def mlflow_server(
    backend_uri: str,
    artifacts: Path,
    port: int | None = None,
    stop: int = signal.SIGTERM,
    workers: int = 1,
    proxied: bool = True,
):
    """`mlflow server` on 127.0.0.1 (on `port`, to restart one) with proxied artifacts; yields its http URI.
    Not `proxied`, the server hands clients the artifact directory itself, and they write there directly
    (shared storage on a cluster).

    Stopped with `stop` at the end: SIGTERM lets it finish what it serves, SIGKILL is a crash."""
    port = port or free_port()
    mlflow = Path(sys.executable).with_name("mlflow")
    cmd = [str(mlflow), "server", "--backend-store-uri", backend_uri]
    if proxied:
        cmd += ["--serve-artifacts", "--artifacts-destination", str(artifacts)]
    else:
        cmd += ["--no-serve-artifacts", "--default-artifact-root", str(artifacts)]
    # One uvicorn worker by default: it serves concurrent requests (the trainer's heartbeat beside its logging,
    # two trainers racing) in its thread pool, and each further worker is one more whole MLflow import.
    cmd += ["--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--workers", str(workers)]
    log = open(artifacts.parent / "mlflow-server.log", "a")
    # MLflow 3's server also starts four huey job consumers, each a whole MLflow import (270 MB), for
    # server-side jobs these tests never submit: on two cores they slowed every start and restart.
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    uri = ServerUri(f"http://127.0.0.1:{port}")
    uri.pgid = proc.pid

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


class StallingProxy:
    """A TCP proxy on 127.0.0.1 to a local port; after stall() it is a network path that hangs: it accepts
    connections and reads requests, and answers nothing. Closing it drops every connection."""

    def __init__(self, port: int):
        self.upstream, self.stalled, self.closed = port, threading.Event(), threading.Event()
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.uri = f"http://127.0.0.1:{self.listener.getsockname()[1]}"
        self.sockets: list[socket.socket] = [self.listener]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.closed.is_set():
            try:
                client = self.listener.accept()[0]
                server = socket.create_connection(("127.0.0.1", self.upstream), timeout=5)
            except OSError:
                return  # closed
            self.sockets += [client, server]
            for src, dst in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(src, dst), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        src.settimeout(None)
        with contextlib.suppress(OSError):
            while data := src.recv(65536):
                if not self.stalled.is_set():
                    dst.sendall(data)
        if not self.stalled.is_set():  # a hung path passes on no close either
            with contextlib.suppress(OSError):
                dst.shutdown(socket.SHUT_WR)

    def stall(self) -> None:
        self.stalled.set()

    def close(self) -> None:
        self.closed.set()
        for sock in self.sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def __enter__(self) -> StallingProxy:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
