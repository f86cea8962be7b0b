"""What a store holds after benchmarks/store_load.py's load, what its clients saw, what serving it
cost, and the table of all three; and the fault injected while it runs.

The rows are counted in the database itself (PostgreSQL or the SQLite file), not through MLflow, so
a row MLflow stored twice or not at all shows; the CPU is read from /proc for the server's process
group and the database's processes.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import multiprocessing
import os
import threading
import time
from pathlib import Path

KINDS = {"log_batch": lambda kw: "log_batch " + "+".join(k for k in ("metrics", "params", "tags") if kw.get(k))}
TIMED = ("create_run", "get_run", "log_batch", "log_artifact", "list_artifacts", "search_runs", "set_terminated",
         "delete_tag", "get_metric_history", "get_experiment_by_name")  # fmt: skip


def instrument(stats: dict) -> None:
    """Time every MlflowClient call of this process by kind; count urllib3's retries and the saver's warnings."""
    from mlflow import MlflowClient

    for name in TIMED:
        original = getattr(MlflowClient, name)

        def timed(self, *args, _original=original, _name=name, **kwargs):
            kind = KINDS.get(_name, lambda kw: _name)(kwargs)
            start = time.perf_counter()
            try:
                return _original(self, *args, **kwargs)
            except Exception:
                stats["errors"][kind] += 1
                raise
            finally:
                stats["latency"][kind].append(time.perf_counter() - start)

        setattr(MlflowClient, name, timed)

    class Count(logging.Handler):
        def emit(self, record):
            text = record.getMessage()
            if "Retrying" in text or "Retry(" in text:
                stats["retries"] += 1
            if "tracking store is unreachable" in text:
                stats["outages"] += 1

    logging.getLogger("urllib3").addHandler(Count())
    logging.getLogger("urllib3").setLevel(logging.WARNING)
    logging.getLogger("curiosity").addHandler(Count())


def cpu_ticks(pids: set[int]) -> dict[int, int]:
    ticks = {}
    for pid in pids:
        with contextlib.suppress(OSError):
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            ticks[pid] = int(fields[11]) + int(fields[12])  # utime + stime
    return ticks


def processes(pgid: int | None, user: str | None) -> set[int]:
    """Processes of a process group, or of a user (PostgreSQL's backends come and go with connections)."""
    import pwd

    uid = pwd.getpwnam(user).pw_uid if user else None
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            if (
                pgid is not None
                and os.getpgid(int(entry.name)) == pgid
                or uid is not None
                and entry.stat().st_uid == uid
            ):
                found.add(int(entry.name))
    return found


class CpuShare:
    """The share of this machine's cores that a set of processes used, sampled every second."""

    def __init__(self, find):
        self.find, self.first, self.last, self.done = find, {}, {}, threading.Event()
        self.first = cpu_ticks(find())
        self.start = time.monotonic()
        threading.Thread(target=self._sample, daemon=True).start()

    def _sample(self) -> None:
        while not self.done.wait(1.0):
            self.last.update(cpu_ticks(self.find()))

    def share(self) -> float:
        self.done.set()
        used = sum(t - self.first.get(pid, 0) for pid, t in self.last.items())
        return used / os.sysconf("SC_CLK_TCK") / (time.monotonic() - self.start) / len(os.sched_getaffinity(0))


class IoStall:
    """The share of the wall time in which some task of this machine waited for I/O (Linux's PSI)."""

    def __init__(self):
        self.first, self.start = self.total(), time.monotonic()

    @staticmethod
    def total() -> float | None:
        with contextlib.suppress(OSError):
            some = Path("/proc/pressure/io").read_text().splitlines()[0]
            return float(some.rsplit("total=", 1)[1]) / 1e6  # microseconds
        return None

    def share(self) -> float | None:
        now = self.total()
        return None if now is None or self.first is None else (now - self.first) / (time.monotonic() - self.start)


class Fault:
    """`restart(down_s)` called `at` seconds after `begun` is set (by the first worker ready to run), unless
    cancelled first: the fault then falls while the runs write, however long their processes took to start."""

    def __init__(self, restart, at: float, down_s: float):
        self.begun, self.cancelled = multiprocessing.get_context("spawn").Event(), threading.Event()
        self.thread = threading.Thread(target=self._inject, args=(restart, at, down_s), daemon=True)
        self.thread.start()

    def _inject(self, restart, at: float, down_s: float) -> None:
        while not self.begun.wait(0.5):
            if self.cancelled.is_set():
                return
        if not self.cancelled.wait(at):
            restart(down_s)

    def over(self) -> None:
        """Once it is over (the store back), or never, if the load never began."""
        if not self.begun.is_set():
            self.cancelled.set()
        self.thread.join()


def read_back(db_uri: str, metrics: list[str], updates: int, runs: int) -> dict:
    """What the store holds for the `load` experiment's runs against what `runs` runs logged: each of
    `metrics` at steps 128, 256, ... of `updates` updates. Counted in the database itself, one query."""
    import sqlalchemy as sa

    expected = {(key, 128 * u) for key in metrics for u in range(1, updates + 1)}
    engine = sa.create_engine(db_uri)
    with engine.connect() as db:
        exp = db.execute(sa.text("select experiment_id from experiments where name = 'load'")).scalar_one()
        status = dict(
            db.execute(sa.text("select run_uuid, status from runs where experiment_id = :e"), {"e": exp}).all()
        )
        counts = db.execute(sa.text("select run_uuid, key, step, count(*) from metrics group by run_uuid, key, step"))
        stored: dict[str, dict] = collections.defaultdict(dict)
        for run, key, step, n in counts:
            if run in status:
                stored[run][(key, step)] = n
        ckpts = {r for (r,) in db.execute(sa.text("select run_uuid from tags where key = 'checkpoint'")) if r in status}
    engine.dispose()
    return {
        "runs": len(status), "finished": sum(s == "FINISHED" for s in status.values()), "checkpointed": len(ckpts),
        "rows_logged": len(expected) * runs,
        "rows_stored": sum(len(keys) for keys in stored.values()),
        "missing": sum(len(expected - stored[r].keys()) for r in status) + len(expected) * (runs - len(status)),
        "duplicated": sum(n - 1 for keys in stored.values() for n in keys.values()),
    }  # fmt: skip


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def outcome(stats: dict) -> dict:
    """What the runs' clients saw: each kind of call's latencies and errors, retries, lease losses, failures."""
    calls = {}
    for kind, v in sorted(stats["latency"].items()):
        calls[kind] = {"n": len(v), "p50_s": percentile(v, 0.5), "p99_s": percentile(v, 0.99), "max_s": max(v),
                       "errors": stats["errors"].get(kind, 0)}  # fmt: skip
    return {"checkpoint_mb": stats.get("checkpoint_mb"), "lease_lost": stats["lease_lost"], "outages": stats["outages"],
            "failed": stats["failed"][:5], "failed_n": len(stats["failed"]), "retries": stats["retries"],
            "calls": calls}  # fmt: skip


def merge(parts: list[dict]) -> dict:
    stats: dict = {"latency": collections.defaultdict(list), "errors": collections.Counter(), "retries": 0,
                   "outages": 0, "lease_lost": 0, "failed": []}  # fmt: skip
    for part in parts:
        for kind, values in part["latency"].items():
            stats["latency"][kind] += values
        stats["errors"].update(part["errors"])
        for key in ("retries", "outages", "lease_lost", "failed"):
            stats[key] += part[key]
        stats["checkpoint_mb"] = part["checkpoint_mb"]
    return stats


def held_up(r: dict) -> bool:
    """Nothing lost: every row stored once, every run FINISHED, no lease lost, and no outage taken for one
    where no fault was injected (with one, riding it out in the spool is what is asked)."""
    outages = 0 if r.get("fault") else r["outages"]
    return r["missing"] == r["duplicated"] == r["lease_lost"] == outages == 0 and r["finished"] == r["runs"]


def share(cpu: float | None, absent: str = "in the runs' processes") -> str:
    return absent if cpu is None else f"{cpu:.0%}"


def report(r: dict) -> str:
    held = held_up(r)
    failed = r.get("failed_n", len(r["failed"]))  # entries recorded before the count: none failed
    server = f", mlflow server --workers {r['workers']}" if r["workers"] else ""
    server += ", checkpoints written to the artifact store directly" if r.get("artifacts") == "direct" else ""
    lines = [f"{r['store']}: {r['runs']} runs in {r['procs']} processes{server}; {r['updates']} updates every "
             f"{r['update_s']:g} s, a checkpoint every "
             f"{r['checkpoint_minutes']:g} min ({r['checkpoint_mb']:.0f} MB); {r['wall_s']:.0f} s", "",
             "| rows logged | stored | missing | duplicated | runs FINISHED | checkpointed | lease losses | outages "
             "| failed | retries | server CPU | database CPU | clients' CPU | I/O stalled |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
             f"| {r['rows_logged']} | {r['rows_stored']} | {r['missing']} | {r['duplicated']} | {r['finished']} of "
             f"{r['runs']} | {r['checkpointed']} | {r['lease_lost']} | {r['outages']} | {failed} | "
             f"{r['retries']} | {share(r['server_cpu'])} | {share(r['db_cpu'])} | {share(r.get('clients_cpu'), '')} "
             f"| {share(r.get('io_stalled'), '')} |",
             "",
             "| call | n | p50 ms | p99 ms | max ms | errors |", "|---|---|---|---|---|---|"]  # fmt: skip
    for kind, c in r["calls"].items():
        lines.append(f"| {kind} | {c['n']} | {c['p50_s'] * 1e3:.0f} | {c['p99_s'] * 1e3:.0f} | {c['max_s'] * 1e3:.0f} "
                     f"| {c['errors']} |")  # fmt: skip
    if r.get("fault"):
        lines += ["", f"fault: the {r['fault']} killed {r['fault_at']:g} s in, back {r['fault_s']:g} s later"]
    lines += ["", f"held: {'yes' if held else 'NO'}"] + [f"  {f}" for f in r["failed"]]  # the first five
    return "\n".join(lines)
