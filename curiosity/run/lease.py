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

from curiosity.config import ConfigError
from curiosity.process import alive
from curiosity.run.errors import RunInProgress
from curiosity.schema import LEASE_EXPIRES_TAG, LEASE_TAG

log = logging.getLogger(__name__)

LEASE_CONFIRM_S = 0.5  # two launches that write the lease at once both read it back after this; one wins
MIN_RETRIED_TIMEOUT_S = 5  # an attempt shorter than this is not worth retrying: the lease allows one longer one
# MLflow's HTTP client settings, read on every request: its defaults (120 s per attempt, 7 retries)
# let one request to a hung server outlast any lease.
HTTP_SETTINGS = ("MLFLOW_HTTP_REQUEST_TIMEOUT", "MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR")
_SET_HERE: dict[str, str] = {}  # the values bound_store_requests set in this process


def new_holder() -> str:
    """Who holds a lease: this host, this process, and a nonce (a pid can be reused)."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def holder_process(holder: str) -> tuple[str, int]:
    """The host and the pid of a lease's holder."""
    host, _, rest = holder.partition(":")
    return host, int(rest.partition(":")[0] or 0)


def lease_tags(holder: str, seconds: float) -> dict[str, str]:
    """The run's lease tags for `holder`, expiring `seconds` from now."""
    return {LEASE_TAG: holder, LEASE_EXPIRES_TAG: f"{time.time() + seconds:.3f}"}


def longest_request(timeout: int, retries: int, backoff: int) -> float:
    """How long one MLflow request can take at most: each attempt may wait `timeout` to connect and
    again to read, and urllib3 sleeps backoff * 2^(k-1) (at most 120 s) before the k-th retry, k >= 2."""
    return (retries + 1) * 2 * timeout + sum(min(120, backoff * 2 ** (k - 1)) for k in range(2, retries + 1))


def store_request_limits(lease_seconds: float) -> dict[str, int]:
    """MLflow's HTTP settings under which a request gives up within lease_seconds / 2: the heartbeat
    renews every lease_seconds / 4, so a renewal that fails still leaves time for another before expiry."""
    budget = lease_seconds / 2
    timeout = int((budget - longest_request(0, 2, 1)) // longest_request(1, 2, 0))
    if timeout >= MIN_RETRIED_TIMEOUT_S:
        return dict(zip(HTTP_SETTINGS, (min(timeout, 120), 2, 1), strict=True))
    # A short lease: one attempt with the longest wait it allows, rather than three a busy server cannot answer.
    return dict(zip(HTTP_SETTINGS, (max(1, int(budget // 2)), 0, 1), strict=True))


def bound_store_requests(uri: str, lease_seconds: float) -> None:
    """Make every request to a tracking server give up well within the lease, so a hung server or
    network path surfaces as an error (an outage, the spool) instead of a call that outlasts the lease.
    Settings the user exported are kept if they fit; if not, the run is refused before it starts.
    Those this process set for an earlier run are not the user's: a run with a shorter lease gets its own.
    A database or file store has no such requests: its calls are bounded by its own lock timeouts."""
    if not uri.startswith(("http://", "https://")):
        return
    limits = store_request_limits(lease_seconds)
    users = {
        name: os.environ[name] for name in HTTP_SETTINGS if os.environ.get(name) not in (None, _SET_HERE.get(name))
    }
    chosen = {name: int(users.get(name, value)) for name, value in limits.items()}
    if (worst := longest_request(*chosen.values())) >= lease_seconds:
        given = ", ".join(f"{name}={value}" for name, value in users.items())
        raise ConfigError(
            f"{given} let one request to the tracking server take up to {worst:g} s, not less than "
            f"tracking.lease_seconds={lease_seconds:g}: a hung server would keep this run training past its "
            f"lease; unset them (the run then uses {', '.join(f'{k}={v}' for k, v in limits.items())}) or "
            "raise tracking.lease_seconds"
        )
    values = {name: str(value) for name, value in chosen.items()}
    os.environ.update(values)
    _SET_HERE.update({name: value for name, value in values.items() if name not in users})


class Lease:
    """Which process trains a run, on any store: a tag that a heartbeat thread renews.

    A holder that has not renewed for `seconds` counts as dead (a killed job, a lost node), and so
    does one on this host whose process is gone, so a requeued or re-launched job resumes at once.
    MLflow has no compare-and-set, so a new holder writes the tag, waits LEASE_CONFIRM_S and reads
    it back: of launches that write at once, the last writer wins and the others step back. The
    heartbeat also checks the tag, and `lost` tells the trainer if another process took it over, or
    if the store has not let it renew for longer than `seconds`: past then another launch may take
    the run over, so this one must stop rather than train on beside it. Silence is counted from the
    moment the last renewal that succeeded was sent, whatever request is in flight: a renewal to a
    stopped server neither fails nor returns until it wakes.
    On SQLite (one machine by design) the file lock already excludes a second trainer and a dead
    holder is recognised by its pid, so there is no heartbeat: no second writer thread on the file.
    """

    def __init__(
        self, client: MlflowClient, run_id: str, seconds: float, heartbeat: bool = True, holder: str | None = None
    ):
        self.client, self.run_id, self.seconds, self.heartbeat = client, run_id, seconds, heartbeat
        self.holder = holder or new_holder()
        self._lost: str | None = None
        self.renewed = time.monotonic()  # when the expiry in the store was computed: it holds until then + seconds
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tags(self) -> dict[str, str]:
        return lease_tags(self.holder, self.seconds)

    @property
    def lost(self) -> str | None:
        """Why this launch no longer holds the run, or None while it does."""
        silent = time.monotonic() - self.renewed
        if self._lost is None and self._thread is not None and not self._stop.is_set() and silent > self.seconds:
            return self._silence(silent)
        return self._lost

    def _silence(self, silent: float) -> str:
        return (f"lost the lease of run {self.run_id}: the store has not answered for {silent:.0f} s, past "
                f"tracking.lease_seconds={self.seconds:g}, so another launch may take the run over")  # fmt: skip

    def check_free(self, tags: dict[str, str]) -> None:
        holder = tags.get(LEASE_TAG)
        if not holder or holder == self.holder or time.time() > float(tags.get(LEASE_EXPIRES_TAG) or 0):
            return
        host, pid = holder_process(holder)
        if host == socket.gethostname() and not alive(pid):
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
        while not self._stop.wait(self.seconds / 4):
            try:
                holder = self.client.get_run(self.run_id).data.tags.get(LEASE_TAG)
                if holder != self.holder:
                    self._lost = f"lost the lease of run {self.run_id}: it was taken over by {holder}"
                    return
                sent, expires = time.monotonic(), self.tags()[LEASE_EXPIRES_TAG]
                self.client.log_batch(self.run_id, tags=[RunTag(LEASE_EXPIRES_TAG, expires)])
                self.renewed = sent
            except Exception as err:  # an outage: within the lease, the trainer rides it out
                silent = time.monotonic() - self.renewed
                log.warning("could not renew the lease of run %s for %.0f s: %s", self.run_id, silent,
                            str(err).splitlines()[0][:300])  # fmt: skip
                if silent > self.seconds:
                    self._lost = self._silence(silent)
                    return

    def release(self) -> None:
        lost = self.lost
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if lost is None and self._lost is None:
            with contextlib.suppress(Exception):
                if self.client.get_run(self.run_id).data.tags.get(LEASE_TAG) == self.holder:
                    self.client.delete_tag(self.run_id, LEASE_TAG)
                    self.client.delete_tag(self.run_id, LEASE_EXPIRES_TAG)  # no expiry left of a lease that is gone
