"""When the trainer checkpoints, and where: the tracking store, or local disk while the store is down.

Metrics reach the store together with checkpoints, so the learning curve in the training state is
the buffer: when the store stops answering (past MLflow's own HTTP retries), training goes on, the
checkpoint goes to a local spool file, and the next save that gets through uploads the checkpoint
and every buffered row with its original step. An outage longer than `tracking.outage_minutes`
stops the run with its newest state in the spool; the next launch of the same command resumes from
whichever of the spool and the store is newer.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import torch

from curiosity.config import Config
from curiosity.run.checkpoints import load_checkpoint, save_checkpoint
from curiosity.run.errors import DiskFull, LeaseLost, TrackingOutage, full_disk
from curiosity.run.state import TrainingState
from curiosity.run.store import busy
from curiosity.run.tracker import Tracker
from curiosity.schema import CHECKPOINT_TAG, PREVIOUS_CHECKPOINT_TAG

log = logging.getLogger(__name__)

RETRY_S = 15.0  # while the store is down, how often a save tries it again (one cheap health check)


class Spool:
    """A run's newest checkpoint on local disk, written only while the tracking store is unreachable."""

    def __init__(self, directory: str, run_id: str):
        self.path = Path(directory).expanduser() / f"{run_id}.pt"

    def save(self, ckpt: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        partial = self.path.with_suffix(".partial")
        torch.save(ckpt, partial)
        os.replace(partial, self.path)  # a crash mid-write leaves the previous spool file whole

    def load(self, expect: dict) -> dict | None:
        if not self.path.exists():
            return None
        try:
            ckpt = torch.load(self.path, map_location="cpu", weights_only=True)
        except Exception as err:
            log.error("ignoring the unreadable local checkpoint %s (%s)", self.path, err)
            return None
        if any(ckpt.get(key) != value for key, value in expect.items()):
            log.error("ignoring the local checkpoint %s: it belongs to another run", self.path)
            return None
        return ckpt

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)


def has_checkpoint(run, spool: Spool) -> bool:
    """Whether a resumable run saved a checkpoint (to the store, or the spool in an outage): it resumes from it."""
    tags = run.data.tags
    return bool(tags.get(CHECKPOINT_TAG) or tags.get(PREVIOUS_CHECKPOINT_TAG)) or spool.path.exists()


def newest_checkpoint(tracker: Tracker, spool: Spool) -> dict | None:
    """The run's newest usable checkpoint: the store's, or the spool's if an outage left a later one."""
    load = lambda path: torch.load(path, map_location="cpu", weights_only=True)  # noqa: E731
    mine = {"run_key": tracker.run_key, "run_id": tracker.run_id}  # never another run's checkpoint
    stored = load_checkpoint(tracker.client, tracker.uri, tracker.run_id, load, expect=mine)
    local = spool.load(mine)
    if local is not None and local["update"] > (stored["update"] if stored else 0):
        log.warning("resuming from the local checkpoint %s (update %d), written while the store was down",
                    spool.path, local["update"])  # fmt: skip
        return local
    return stored


class Saver:
    """Checkpoints the state as of the last completed update every `checkpoint_minutes`, at the end,
    and when the run stops early; rides out a tracking outage up to `tracking.outage_minutes`."""

    def __init__(self, tracker: Tracker, state: TrainingState, cfg: Config):
        self.tracker, self.state = tracker, state
        self.seconds = cfg.checkpoint_minutes * 60
        self.outage_limit = cfg.tracking.outage_minutes * 60
        self.spool = Spool(cfg.tracking.spool_dir, tracker.run_id)
        self.last_good: dict | None = None
        self.saved_update, self.flushed_step = state.update, state.curve[-1]["step"] if state.curve else -1
        self.last_try = time.monotonic()
        self.outage_since: float | None = None
        self.disk_full = False

    def completed(self, final: bool) -> None:
        self.last_good = self.state.snapshot()
        wait = self.seconds if self.outage_since is None else min(self.seconds, RETRY_S)
        if final or time.monotonic() - self.last_try >= wait:
            self.save(self.last_good)
        self.check_outage()

    def wait_for_store(self) -> None:
        """After the last update: the run cannot finish before its checkpoint and metrics reach the store."""
        while self.outage_since is not None and self.last_good is not None:
            time.sleep(max(1.0, min(RETRY_S, self.outage_limit / 10)))
            self.check_lease()
            self.save(self.last_good)
            self.check_outage()

    def save(self, snapshot: dict) -> None:
        self.last_try = time.monotonic()
        ckpt = {**snapshot, "run_key": self.tracker.run_key, "run_id": self.tracker.run_id}
        try:
            if self.outage_since is not None and not self.tracker.reachable():
                raise ConnectionError("still unreachable")
            self._upload(ckpt)
        except Exception as err:
            if full_disk(err):
                self.disk_full = True
                raise self._disk_full(ckpt["update"], err) from err
            if self.outage_since is None and not busy(err) and self.tracker.reachable():
                raise  # the store answers: a real error, not an outage
            self._hold_locally(ckpt, err)
            return
        if self.outage_since is not None:
            log.warning("the tracking store is back after %.0f s; checkpoint and metrics up to update %d uploaded",
                        time.monotonic() - self.outage_since, snapshot["update"])  # fmt: skip
            self.outage_since = None
        self.spool.clear()

    def _upload(self, ckpt: dict) -> None:
        tracker, rows = self.tracker, ckpt["curve"]
        save_checkpoint(tracker, lambda path: torch.save(ckpt, path), ckpt["update"])
        tracker.log_rows([row for row in rows if row["step"] > self.flushed_step])
        tracker.log_curve(rows)
        self.saved_update, self.flushed_step = ckpt["update"], rows[-1]["step"] if rows else self.flushed_step

    def _disk_full(self, update: int, err: Exception) -> DiskFull:
        kept = (f"the checkpoint of update {self.saved_update} is kept: free space and run the same command "
                "again, it resumes from there") if self.saved_update else (
                "no checkpoint was saved yet: free space and run the same command again, it starts afresh")  # fmt: skip
        return DiskFull(f"disk full: could not save the checkpoint of update {update} "
                        f"({str(err).splitlines()[0][:300]}); {kept}")  # fmt: skip

    def _hold_locally(self, ckpt: dict, err: Exception) -> None:
        if self.outage_since is None:
            self.outage_since = time.monotonic()
            log.warning("the tracking store is unreachable or busy (%s): training on; metrics are buffered and "
                        "checkpoints go to %s until it answers, for at most tracking.outage_minutes=%g",
                        str(err).splitlines()[0][:300], self.spool.path, self.outage_limit / 60)  # fmt: skip
        try:
            self.spool.save(ckpt)
        except OSError as spool_err:
            log.error("could not write the local checkpoint %s either: %s", self.spool.path, spool_err)

    def check_lease(self) -> None:
        """Stop at once, the state in the spool, if this launch lost its run's lease (Lease.lost says how)."""
        if self.tracker.lease is not None and self.tracker.lease.lost:
            raise LeaseLost(f"{self.tracker.lease.lost}; {self.keep_locally()}")

    def keep_locally(self) -> str:
        """The last completed update to the spool only (the run may have another trainer now); says where."""
        assert self.last_good is not None, "called after an update"
        self.spool.save({**self.last_good, "run_key": self.tracker.run_key, "run_id": self.tracker.run_id})
        return (f"update {self.last_good['update']} is checkpointed in {self.spool.path}; run the same command "
                "again once the store answers: it resumes from there unless another launch trained on")  # fmt: skip

    def check_outage(self) -> None:
        if self.outage_since is None or time.monotonic() - self.outage_since < self.outage_limit:
            return
        update = self.last_good["update"] if self.last_good else self.saved_update
        raise TrackingOutage(
            f"the tracking store {self.tracker.uri} has been unreachable for {self.outage_limit / 60:g} min "
            f"(tracking.outage_minutes); update {update} is checkpointed in {self.spool.path}; run the same "
            "command again once the store is back: it resumes from there and uploads the buffered metrics"
        )

    def save_last_good(self) -> None:
        """On the way out (a signal, divergence, a crash): the last completed update, if not yet saved."""
        if self.last_good is None or self.last_good["update"] <= self.saved_update or self.disk_full:
            return  # nothing new, or a disk that was full a moment ago
        try:
            self.save(self.last_good)
            log.info("saved the checkpoint of update %d before stopping", self.last_good["update"])
        except Exception as err:
            log.error("could not save the checkpoint of update %d: %s", self.last_good["update"], err)
