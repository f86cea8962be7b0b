"""What stops a run: the exceptions the trainer raises (the signals' among them: `StopSignals`), and
for each the outcome a sweep job records and the exit status a single run gives (one table, `STOPS`,
that run.py reads)."""

from __future__ import annotations

import errno
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

from curiosity.config import ConfigError, RankLost


class RunInProgress(RuntimeError):
    """The same experiment is being trained by another live process (on this machine or another)."""


class CheckpointError(RuntimeError):
    """No checkpoint of the run can be used: the message says which were tried and why."""


class Diverged(RuntimeError):
    """A quantity that must be finite is not: the run stops FAILED at that update, its last good checkpoint kept."""


class TrackingOutage(RuntimeError):
    """The tracking store stayed unreachable past tracking.outage_minutes: the newest state is on local disk."""


class LeaseLost(RuntimeError):
    """This launch no longer holds its run's lease (taken over, or not renewed for lease_seconds): it stops."""


class JobKilled(RuntimeError):
    """A sweep job's training process died of a signal it cannot catch (SIGKILL: the OOM killer, kill -9)."""


class DiskFull(RuntimeError):
    """A checkpoint or its metrics did not fit on the disk (or quota): the run stops resumable, its last one kept."""


class Preempted(BaseException):
    """SIGTERM (a scheduler's preemption or time limit): checkpoint, mark the run resumable (KILLED), exit.

    A BaseException, like KeyboardInterrupt, so that no `except Exception` on the way swallows it.
    `requeue`, set when submitit asked for a requeue (SIGUSR2), is submitit's own signal handler:
    called once the checkpoint is saved, it requeues the SLURM job, which then resumes the run.
    """

    requeue: Callable | None = None


class Outcome(StrEnum):
    """What one job of a sweep did: the `status` of its outcome.json, counted in the sweep's last lines.
    A dry run records its run's `RunState` instead (curiosity/run/store.py)."""

    FINISHED = "finished"
    ALREADY_FINISHED = "already finished"
    FAILED = "failed"
    BUSY = "busy"
    OUTAGE = "outage"
    DISK_FULL = "disk full"
    LEASE_LOST = "lease lost"
    PREEMPTED = "preempted"
    RANK_LOST = "rank lost"
    KILLED = "killed"  # its training process killed outright (curiosity/study/isolation.py)
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class Stop:
    outcome: Outcome
    exit_code: int  # a single run's exit status (a sweep job records the outcome and goes on)


EXIT_BAD_INPUT = 2  # the config, the store or a checkpoint cannot train: the message says why

STOPS: dict[type[BaseException], Stop] = {
    ConfigError: Stop(Outcome.FAILED, EXIT_BAD_INPUT),
    CheckpointError: Stop(Outcome.FAILED, EXIT_BAD_INPUT),
    RunInProgress: Stop(Outcome.BUSY, EXIT_BAD_INPUT),
    Diverged: Stop(Outcome.FAILED, 3),  # the last good checkpoint is kept
    LeaseLost: Stop(Outcome.LEASE_LOST, 4),  # its state is in the local spool; run it again
    DiskFull: Stop(Outcome.DISK_FULL, 74),  # EX_IOERR: the last saved checkpoint is kept; free space, run it again
    TrackingOutage: Stop(Outcome.OUTAGE, 75),  # EX_TEMPFAIL: its state is on local disk; run it again later
    RankLost: Stop(Outcome.RANK_LOST, 76),  # another rank died or hung: checkpointed, resumable; run it again
    Preempted: Stop(Outcome.PREEMPTED, 128 + signal.SIGTERM),  # checkpointed, resumable: the same command again
    KeyboardInterrupt: Stop(Outcome.INTERRUPTED, 128 + signal.SIGINT),
}


def how_it_stops(err: BaseException) -> Stop | None:
    """The outcome and exit status of an expected stop; None for anything else (a bug, SystemExit)."""
    return next((stop for kind, stop in STOPS.items() if isinstance(err, kind)), None)


class StopSignals:
    """SIGTERM raises Preempted in the main thread, SIGINT KeyboardInterrupt, and each is also kept.

    Kept, because Python raises a signal's exception wherever the main thread is, and there it can be
    lost: raised inside a finaliser (a `__del__`, a weakref callback the garbage collector runs), it
    is printed as "Exception ignored" and training goes on, as if the signal never came. So the
    loop calls `check()` after every update, which raises the kept exception if it got lost.
    Under submitit, SIGUSR2 means "requeue me" (a time limit near, or a preemption, which sends
    SIGTERM first), and submitit's handler requeues the job and exits at once, wherever the trainer
    is. So SIGUSR2 raises Preempted too, and when it came, the exception carries submitit's handler
    for run.py to call once the checkpoint is saved. A SIGTERM alone (scancel) stops without a
    requeue. A SIGTERM or SIGUSR2 after the first is noted, not raised: the checkpoint must get written.
    With `at_once=False` (a rank of a run on several processes) the first is only kept too: the ranks
    agree after each update to stop together (trainer.agree_to_stop), where no collective is half done.
    """

    def __init__(self, at_once: bool = True):
        self.at_once = at_once

    def __enter__(self):
        self.previous: dict[int, object] = {}
        self.requeue_requested = False
        self.stop: BaseException | None = None
        if threading.current_thread() is not threading.main_thread():
            return self
        usr2 = signal.getsignal(signal.SIGUSR2)
        self.submitit = usr2 if callable(usr2) and "submitit" in getattr(usr2, "__module__", "") else None
        for signum in (signal.SIGTERM, signal.SIGUSR2) if self.submitit else (signal.SIGTERM,):
            self.previous[signum] = signal.signal(signum, self._raise)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # Ctrl-C, unless something else took it
            self.previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._raise)
        return self

    def _raise(self, signum, frame):
        self.requeue_requested |= signum == signal.SIGUSR2
        for other in self.previous:
            if other != signal.SIGINT:  # a second Ctrl-C still interrupts, as Python's own handler does
                signal.signal(other, self._note)
        if signum == signal.SIGINT:
            self.stop = KeyboardInterrupt()
        else:
            self.stop = Preempted(f"{signal.Signals(signum).name}: preempted; resumable from its last checkpoint")
        if self.at_once:
            raise self.stop

    def _note(self, signum, frame):
        self.requeue_requested |= signum == signal.SIGUSR2

    def check(self) -> None:
        """Raise the signal's exception again if the place it was raised at lost it."""
        if self.stop is not None:
            raise self.stop

    def __exit__(self, exc_type, exc, tb):
        for signum, previous in self.previous.items():
            signal.signal(signum, previous)
        if isinstance(exc, Preempted) and self.requeue_requested:
            exc.requeue = self.submitit
        return False


def full_disk(err: BaseException | None) -> bool:
    """Whether this error, or one it came from, is a full disk or quota (MLflow and SQLAlchemy wrap the OS's)."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if any(words in str(err) for words in ("No space left on device", "database or disk is full")):
            return True
        err = err.__cause__ or err.__context__
    return False


def stop_reason(err: BaseException) -> str:
    """What stopped a run, in the one wording its last log line, its tag and its sweep's outcome share."""
    if isinstance(err, KeyboardInterrupt):
        return "SIGINT (Ctrl-C): interrupted; resumable from its last checkpoint"
    if isinstance(err, Preempted | DiskFull | LeaseLost | RankLost | JobKilled):
        return str(err)  # "SIGTERM: preempted; resumable from its last checkpoint", "disk full: ...", ...
    return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
