"""One job's death is one job's: a local sweep's job trains in a child process of the launcher's worker.

The kernel's OOM killer (or a `kill -9`) takes the process that holds the memory: the training. If
that were joblib's loky worker itself, the pool would break (`TerminatedWorkerError`), kill the
sweep's other running jobs and start no more; Hydra's basic launcher, which runs every job in its own
process, would die with it. Forked off, the training is the only thing lost: the worker sees its
child die, marks the run KILLED (resumable from its last checkpoint), records the job as `killed`
for the sweep's summary and hands the launcher a result like any other job's. The other way round,
a training process whose worker is killed checkpoints and stops. SLURM and Ray already give each
job its own process.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
from collections.abc import Callable
from typing import cast

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from curiosity.process import available_cores
from curiosity.run.errors import JobKilled, Outcome
from curiosity.run.tracker import record_killed
from curiosity.schema import run_key
from curiosity.study.cores import is_multirun, share_machine
from curiosity.study.sweep import record_outcome, stop_with_the_launcher
from curiosity.study.validation import validate

log = logging.getLogger(__name__)

LOCAL_LAUNCHERS = ("BasicLauncher", "JoblibLauncher")


def isolated(cfg: DictConfig) -> bool:
    """Whether this job trains in a child: a local sweep's job that trains (a dry run has nothing to lose)."""
    launcher = str(HydraConfig.get().launcher.get("_target_", "")) if is_multirun() else ""
    return launcher.endswith(LOCAL_LAUNCHERS) and not cfg.get("dry_run")


def in_child(job: Callable[[DictConfig], str], cfg: DictConfig) -> str:
    """job(cfg) in a forked child, which records its own outcome; its status, or what it raised (Ctrl-C).

    SIGTERM to this process (a launcher gone, `kill`) is passed on to the child, which checkpoints;
    Ctrl-C reaches the child from the terminal, as it reaches every process of the sweep."""
    fork = multiprocessing.get_context("fork")  # before torch loads: the child imports it, this process never
    receive, send = fork.Pipe(duplex=False)
    child = fork.Process(target=_child, args=(send, job, cfg), name="curiosity-job")
    child.start()
    send.close()
    pid = cast(int, child.pid)
    with _passing_on(pid):
        try:
            kind, value = receive.recv()
        except EOFError:  # it died without a word
            kind, value = "died", None
        child.join()
    if kind == "status":
        return value
    if kind == "raise":
        raise value
    return _killed(cfg, pid, child.exitcode or 0)


def _child(send, job: Callable[[DictConfig], str], cfg: DictConfig) -> None:
    message: tuple[str, object]
    try:
        with stop_with_the_launcher(parent=True):  # its worker killed: it checkpoints and stops, as for a launcher
            message = ("status", job(cfg))
    except BaseException as err:  # KeyboardInterrupt, SystemExit: raised again in the parent
        message = ("raise", err)
    send.send(message)


@contextlib.contextmanager
def _passing_on(pid: int):
    def pass_on(signum, frame):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signum)

    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, pass_on),
                signal.SIGINT: signal.signal(signal.SIGINT, signal.SIG_IGN)}  # fmt: skip
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _killed(cfg: DictConfig, pid: int, exitcode: int) -> str:
    how = signal.Signals(-exitcode).name if exitcode < 0 else f"exit status {exitcode}"
    err = JobKilled(f"{how}: its training process (pid {pid}) was killed (the kernel's OOM killer, or kill -9); "
                    "resumable from its last checkpoint: run the same command again")  # fmt: skip
    typed = share_machine(validate(cfg), available_cores())  # it validated in the child
    try:
        record_killed(typed.tracking, run_key(typed), pid, str(err))
    except Exception as store_err:  # the store down too: the run reads RUNNING, its lease that of a dead process
        log.error("could not mark the run of the killed job KILLED: %s", str(store_err).splitlines()[0][:300])
    log.error("job %s: %s", Outcome.KILLED, err)
    record_outcome(Outcome.KILLED, typed, err)
    return Outcome.KILLED
