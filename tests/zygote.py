"""`python run.py ARGS` for the tests, without paying for its imports each time.

A process that trains imports torch, torch._dynamo (the optimiser loads it on its first step) and MLflow
before its first step: 7-10 s on 2 cores, and most end-to-end tests start one or more. This is a zygote (as
Android's and Chromium's): one process per xdist worker imports what run.py imports, then, for each
run, forks a child that runs run.py as `__main__` with the run's argv, cwd, environment and files for
stdout and stderr, and reports its exit status. The child is a process of its own (its own pid, its own
session for background runs, its own signals and exit status), running the same run.py from its first
line: only the imports are done already. run.py's own `process.configure()` runs in the child, with the
child's environment, as in a fresh interpreter; the child ends as the interpreter does (threads joined,
atexit handlers run, files flushed) without tearing down each module, which in a fork would copy every
page of the zygote's heap. What the child starts (env workers, joblib's workers) starts fresh, as ever.

Used by conftest.cli() where that is exact: not under coverage (whose tracer would be forked), and only
for an environment that differs from the zygote's in variables no preloaded module reads at import
(READ_WHEN_USED below). Anything else gets a fresh interpreter.

Protocol: one JSON request a line on stdin ({argv, cwd, env, out, err, rc, session}), one line back
with the child's pid; the exit status (as subprocess reports it: -N for signal N) is written to `rc` once
the child has been reaped.
"""

from __future__ import annotations

import atexit
import gc
import json
import logging
import os
import runpy
import selectors
import sys
import threading
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUN_PY = str(ROOT / "run.py")


# run.py's imports and what its first minutes load: torch and torch._dynamo, MLflow with its SQLite and
# HTTP stores, Hydra's joblib launcher, the env families. Not the maze's renderer: importing it starts
# OpenGL threads, which a fork does not carry.
PRELOAD = ("hydra", "torch._dynamo", "curiosity.study.sweep", "curiosity.run.trainer", "curiosity.study.validation",
           "mlflow.store.tracking.sqlalchemy_store", "mlflow.store.tracking.rest_store",
           "hydra_plugins.hydra_joblib_launcher.joblib_launcher", "curiosity.envs.atari",
           "curiosity.envs.atari_vector", "curiosity.envs.mario", "curiosity.envs.pong2p", "curiosity.envs.gym_env",
           "curiosity.envs.vector")  # fmt: skip


def preload():
    """What run.py loads before its first step; returns the log record factory from before configure()."""
    sys.path.insert(0, str(ROOT))
    factory = logging.getLogRecordFactory()
    from curiosity import process

    process.configure()  # as run.py's first line does, before torch loads
    import importlib

    for module in PRELOAD:
        importlib.import_module(module)

    return factory


def child(request: dict, factory) -> None:
    """In the forked child: become the run's process, then run run.py as `__main__` (never returns)."""
    if request["session"]:
        os.setsid()
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    for fd, path in ((1, request["out"]), (2, request["err"])):
        out = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(out, fd)
        os.close(out)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    from curiosity import process

    process._configured = False  # run.py configures its process itself, with this environment
    logging.setLogRecordFactory(factory)
    sys.argv = [RUN_PY, *request["argv"]]
    sys.path[0] = str(ROOT)
    try:
        runpy.run_path(RUN_PY, run_name="__main__")
        code = 0
    except SystemExit as stop:
        code = exit_status(stop.code)
    except BaseException:
        traceback.print_exc()  # as the interpreter does with an uncaught exception
        code = 1
    # The interpreter's own exit (threads joined, atexit handlers run, files flushed), less its teardown of
    # every module: in a fork that would copy every page of the zygote's heap first.
    threading._shutdown()
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def exit_status(code) -> int:
    """As the interpreter turns `sys.exit(code)` into a status."""
    if code is None or isinstance(code, int):
        return code or 0
    print(code, file=sys.stderr)
    return 1


def reap(pending: dict[int, str]) -> None:
    while pending:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        path = pending.pop(pid, None)
        if path is not None:
            Path(path + ".tmp").write_text(str(os.waitstatus_to_exitcode(status)))
            os.replace(path + ".tmp", path)


def serve() -> None:
    factory = preload()
    gc.freeze()  # what is loaded stays out of the children's collections: their pages stay shared
    pending: dict[int, str] = {}
    sel = selectors.DefaultSelector()
    sel.register(sys.stdin, selectors.EVENT_READ)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    while True:
        if sel.select(timeout=0.05):
            line = sys.stdin.readline()
            if not line:  # the test worker is gone
                return
            request = json.loads(line)
            pid = os.fork()
            if pid == 0:
                child(request, factory)
            pending[pid] = request["rc"]
            sys.stdout.write(f"{pid}\n")
            sys.stdout.flush()
        reap(pending)


if __name__ == "__main__":
    serve()


# -- the test worker's side ------------------------------------------------------------------------

# What the zygote's children may see differ from the zygote's own environment: what is read when used
# (MLflow's variables: the store, the HTTP retries; Hydra's traceback switch; the sweep's parent run, which
# an in-process sweep of an earlier test leaves set), what only modules the zygote does not load read at
# import (pygame's and SDL's, set by PettingZoo in an earlier test's process; pyglet's, set when the
# maze's renderer loaded in one), what torch sets once it compiles (inductor's cache folder, read when
# compiling, which no run does), and pytest's name of the test running now.
READ_WHEN_USED = ("MLFLOW_", "_MLFLOW_", "HYDRA_FULL_ERROR", "CURIOSITY_PARENT_RUN_ID", "PYGAME_", "SDL_",
                  "PYGLET_", "TORCHINDUCTOR_CACHE_DIR", "PYTEST_CURRENT_TEST")  # fmt: skip


def under_coverage() -> bool:
    """Whether pytest-cov measures this process (its tracer would be forked with the zygote's data file)."""
    coverage = sys.modules.get("coverage")
    return coverage is not None and coverage.Coverage.current() is not None


class Forked:
    """The part of subprocess.Popen the tests use (pid, poll, wait, returncode), for a zygote's child."""

    def __init__(self, pid: int, rc: Path, args: list[str]):
        self.pid, self._rc, self.args, self.returncode = pid, rc, args, None
        self.files = rc.parent  # its stdout, stderr and exit status

    def poll(self) -> int | None:
        if self.returncode is None and self._rc.exists():
            self.returncode = int(self._rc.read_text())
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        import subprocess
        import time

        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.05)
        return self.returncode


class Zygote:
    def __init__(self, env: dict[str, str]):
        import subprocess

        self.env = {k: v for k, v in env.items() if not k.startswith(READ_WHEN_USED)}
        self.proc = subprocess.Popen([sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     env=self.env, text=True, cwd=ROOT)  # fmt: skip
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the zygote did not start")

    def serves(self, env: dict[str, str]) -> bool:
        """Whether a child with this environment would run as it would in a fresh interpreter."""
        return self.proc.poll() is None and not self.differences(env)

    def differences(self, env: dict[str, str]) -> list[str]:
        """The variables, read at import, whose values in `env` are not the zygote's."""
        keys = {k for k in set(env) | set(self.env) if not k.startswith(READ_WHEN_USED)}
        return sorted(k for k in keys if env.get(k) != self.env.get(k))

    def start(self, argv: list[str], cwd, env: dict[str, str], out: Path, err: Path, session: bool) -> Forked:
        rc = out.with_suffix(".rc")
        request = {"argv": [str(a) for a in argv], "cwd": str(cwd), "env": env, "out": str(out), "err": str(err),
                   "rc": str(rc), "session": session}  # fmt: skip
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return Forked(int(self.proc.stdout.readline()), rc, [sys.executable, RUN_PY, *request["argv"]])

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=30)
