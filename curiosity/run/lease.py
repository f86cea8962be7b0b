"""Which process trains a run: a lease tag on the run, renewed by a heartbeat thread on a server store."""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
import uuid

from mlflow import MlflowClient
from mlflow.entities import RunTag

from curiosity.process import alive
from curiosity.run.errors import RunInProgress
from curiosity.schema import LEASE_EXPIRES_TAG, LEASE_TAG

log = logging.getLogger(__name__)

LEASE_CONFIRM_S = 0.5  # two launches that write the lease at once both read it back after this; one wins


def new_holder() -> str:
    """Who holds a lease: this host, this process, and a nonce (a pid can be reused)."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def lease_tags(holder: str, seconds: float) -> dict[str, str]:
    """The run's lease tags for `holder`, expiring `seconds` from now."""
    return {LEASE_TAG: holder, LEASE_EXPIRES_TAG: f"{time.time() + seconds:.3f}"}


class Lease:
    """Which process trains a run, on any store: a tag that a heartbeat thread renews.

    A holder that has not renewed for `seconds` counts as dead (a killed job, a lost node), and so
    does one on this host whose process is gone, so a requeued or re-launched job resumes at once.
    MLflow has no compare-and-set, so a new holder writes the tag, waits LEASE_CONFIRM_S and reads
    it back: of launches that write at once, the last writer wins and the others step back. The
    heartbeat also checks the tag, and `lost` tells the trainer if another process took it over, or
    if the store has not let it renew for longer than `seconds`: past then another launch may take
    the run over, so this one must stop rather than train on beside it.
    On SQLite (one machine by design) the file lock already excludes a second trainer and a dead
    holder is recognised by its pid, so there is no heartbeat: no second writer thread on the file.
    """

    def __init__(
        self, client: MlflowClient, run_id: str, seconds: float, heartbeat: bool = True, holder: str | None = None
    ):
        self.client, self.run_id, self.seconds, self.heartbeat = client, run_id, seconds, heartbeat
        self.holder = holder or new_holder()
        self.lost: str | None = None
        self.renewed = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tags(self) -> dict[str, str]:
        return lease_tags(self.holder, self.seconds)

    def check_free(self, tags: dict[str, str]) -> None:
        holder = tags.get(LEASE_TAG)
        if not holder or holder == self.holder or time.time() > float(tags.get(LEASE_EXPIRES_TAG) or 0):
            return
        host, _, rest = holder.partition(":")
        if host == socket.gethostname() and not alive(int(rest.partition(":")[0] or 0)):
            return  # its process on this host is gone
        raise RunInProgress(
            f"run {self.run_id} is being trained by {holder} (lease renewed until "
            f"{time.strftime('%H:%M:%S', time.localtime(float(tags[LEASE_EXPIRES_TAG])))}); "
            f"if that process is dead, re-launch after then"
        )

    def acquire(self) -> None:
        self.check_free(self.client.get_run(self.run_id).data.tags)
        self.client.log_batch(self.run_id, tags=[RunTag(k, v) for k, v in self.tags().items()])
        self.confirm()

    def confirm(self, wait: bool = True) -> None:
        if wait:
            time.sleep(LEASE_CONFIRM_S)
        holder = self.client.get_run(self.run_id).data.tags.get(LEASE_TAG)
        if holder != self.holder:
            raise RunInProgress(f"run {self.run_id} was taken by {holder}, launched at the same moment")
        if self.heartbeat:
            self._thread = threading.Thread(target=self._heartbeat, name="curiosity-lease", daemon=True)
            self._thread.start()

    def _heartbeat(self) -> None:
        self.renewed = time.monotonic()
        while not self._stop.wait(self.seconds / 4):
            try:
                holder = self.client.get_run(self.run_id).data.tags.get(LEASE_TAG)
                if holder != self.holder:
                    self.lost = f"lost the lease of run {self.run_id}: it was taken over by {holder}"
                    return
                expires = self.tags()[LEASE_EXPIRES_TAG]
                self.client.log_batch(self.run_id, tags=[RunTag(LEASE_EXPIRES_TAG, expires)])
                self.renewed = time.monotonic()
            except Exception as err:  # an outage: within the lease, the trainer rides it out
                silent = time.monotonic() - self.renewed
                log.warning("could not renew the lease of run %s for %.0f s: %s", self.run_id, silent,
                            str(err).splitlines()[0][:300])  # fmt: skip
                if silent > self.seconds:
                    self.lost = (f"lost the lease of run {self.run_id}: the store has not answered for {silent:.0f} s, "
                                 f"past tracking.lease_seconds={self.seconds:g}, so another launch may take the run "
                                 "over")  # fmt: skip
                    return

    def release(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self.lost is None:
            with contextlib.suppress(Exception):
                if self.client.get_run(self.run_id).data.tags.get(LEASE_TAG) == self.holder:
                    self.client.delete_tag(self.run_id, LEASE_TAG)
                    self.client.delete_tag(self.run_id, LEASE_EXPIRES_TAG)  # no expiry left of a lease that is gone
