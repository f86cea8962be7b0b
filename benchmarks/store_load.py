"""How much one store holds: K concurrent runs' lifecycles through the project's own client code.

    python benchmarks/store_load.py --store server --runs 256               # mlflow server on PostgreSQL
    python benchmarks/store_load.py --store sqlite --runs 16                # one SQLite file, local jobs
    python benchmarks/store_load.py --store server --runs 32 --updates 6 --update-s 2 --checkpoint-minutes 0.1
    python benchmarks/store_load.py --store server --runs 64 --fault server     # killed 60 s in, back 10 s later
    python benchmarks/store_load.py --store server --runs 64 --fault database   # PostgreSQL, the same

Each run is the trainer's side of a run without its training: `Tracker.open` (the run, its lease and
heartbeat), its params, then one curve row every --update-s seconds handed to the `Saver`, which
checkpoints every --checkpoint-minutes (the real checkpoint's size: the composed config's agent with
its Adam moments, measured here; --checkpoint-mb for another) with the buffered rows and the curve
artifact, then the end state. The store keeps each run's newest two checkpoints: --runs x 2 x their
size must fit on the disk of the temporary directory, which is deleted at the end.
Runs are threads, --procs processes of them (on SQLite one process per run: a local sweep's jobs);
their starts are spread over one checkpoint interval, as a study's runs are. Afterwards the store is
read back: per run, the metric rows stored against those logged (missing, duplicated), its
checkpoint, its status. Reported: p50 / p99 / max latency of each kind of call, errors and urllib3's
retries, lease losses and outages (none is real here: each is the store giving way), the server's,
the database's and the clients' share of the machine's CPU, and the share of the time some task
waited for the disk (Linux's pressure stall information). Everything is on 127.0.0.1 and stops by itself: each run
makes --updates updates, and the whole benchmark is killed after --timeout-minutes.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import datetime
import io
import json
import multiprocessing
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from store_census import CpuShare, Fault, IoStall, instrument, merge, outcome, processes, read_back, report  # noqa: E402

from curiosity import schema  # noqa: E402

SETTINGS = (
    "store",
    "runs",
    "procs",
    "workers",
    "updates",
    "update_s",
    "checkpoint_minutes",
    "lease_seconds",
    "checkpoint_mb",
    "artifacts",
    "fault",
    "fault_at",
    "fault_s",
)


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", choices=["server", "sqlite"], default="server")
    p.add_argument("--runs", type=int, default=256)
    p.add_argument("--procs", type=int, default=4, help="processes of run threads (server only)")
    p.add_argument("--workers", type=int, default=2, help="the mlflow server's --workers")
    p.add_argument("--artifacts", choices=["proxied", "direct"], default="proxied",
                   help="checkpoints through the server (--serve-artifacts), or written by each run to its "
                        "artifact directory directly (shared storage: --no-serve-artifacts)")  # fmt: skip
    p.add_argument("--updates", type=int, default=72, help="updates per run")
    p.add_argument("--update-s", type=float, default=5.0, help="seconds between a run's updates")
    p.add_argument("--checkpoint-minutes", type=float, default=5.0)
    p.add_argument("--lease-seconds", type=float, default=120.0)
    p.add_argument("--checkpoint-mb", type=float, help="checkpoints of this size, not the real agent's")
    p.add_argument("--fault", choices=["server", "database"], help="killed (then restarted) while the runs write")
    p.add_argument("--fault-at", type=float, default=60.0, help="seconds into the load (its first worker ready)")
    p.add_argument("--fault-s", type=float, default=10.0, help="seconds it stays down")
    p.add_argument("--timeout-minutes", type=float, default=30.0)
    p.add_argument("--no-record", action="store_true", help="print only; do not append to results.jsonl")
    p.add_argument("--note", default="", help="what this run measures, in results.jsonl")
    return p.parse_args(argv)


def checkpoint_template() -> dict:
    """The state a real run checkpoints, less its curve: the default config's agent and optimiser after one step."""
    import torch

    from curiosity.run.state import build_state
    from curiosity.study.validation import validate
    from tests.conftest import compose_config

    cfg = validate(compose_config(["scale=smoke"]))
    state = build_state(cfg, (4, 84, 84), [18], torch.device("cpu"), None, None, 0)
    learner = state.learner()
    for p in learner.agent.parameters():
        p.grad = torch.zeros_like(p)
    learner.optimizer.step()  # Adam's two moments per weight exist from the first step on
    return {k: v for k, v in state.snapshot().items() if k != "curve"}


class Synthetic:
    """What the Saver reads of a TrainingState: the update, the curve, a snapshot (the same tensors each time)."""

    def __init__(self, template: dict):
        self.template, self.update, self.curve = template, 0, []

    def snapshot(self) -> dict:
        return {**self.template, "update": self.update, "curve": list(self.curve)}


def row(update: int, names: tuple[str, ...]) -> dict:
    return {"update": update, "step": update * 128, "frames": update * 512, "time_s": update * 5.0,
            **{name: float(update % 7) / 7 for name in names}}  # fmt: skip


def lifecycle(i: int, args: argparse.Namespace, uri: str, spool: str, template: dict, stats: dict) -> None:
    from curiosity.config import Config, TrackingConfig
    from curiosity.run.errors import LeaseLost
    from curiosity.run.saver import Saver
    from curiosity.run.tracker import Tracker

    tracking = TrackingConfig(uri=uri, experiment="load", lease_seconds=args.lease_seconds, spool_dir=spool)
    cfg = Config(env=None, tracking=tracking, checkpoint_minutes=args.checkpoint_minutes)
    time.sleep(
        i / args.runs * max(args.checkpoint_minutes * 60, args.update_s)
    )  # the study's runs do not start at once
    try:
        with Tracker.open(tracking, f"load-{i:05d}", f"load-{i:05d}", {"load": "true"}) as tracker:
            tracker.log_params({f"param.{k}": k for k in range(120)})  # a run's config, flattened
            state = Synthetic(template)
            saver = Saver(tracker, state, cfg)  # type: ignore[arg-type]  # the part of a TrainingState it reads
            due = time.monotonic()
            for update in range(1, args.updates + 1):
                due += args.update_s
                time.sleep(max(0.0, due - time.monotonic()))
                state.update = update
                state.curve.append(row(update, METRICS))
                saver.completed(final=update == args.updates)
                saver.check_lease()
            saver.wait_for_store()
            tracker.finish()
    except LeaseLost:
        stats["lease_lost"] += 1
    except Exception as err:  # a run the store gave way under: counted, and the store read back tells the rest
        stats["failed"].append(f"{type(err).__name__}: {str(err).splitlines()[0][:200]}")


def worker(ids: list[int], args: argparse.Namespace, uri: str, spool: str, out: str, begun) -> None:
    import torch

    from curiosity import process

    process.configure()
    stats: dict = {"latency": collections.defaultdict(list), "errors": collections.Counter(), "retries": 0,
                   "outages": 0, "lease_lost": 0, "failed": []}  # fmt: skip
    instrument(stats)
    if args.checkpoint_mb is None:
        template = checkpoint_template()
    else:
        template = {"weights": torch.zeros(int(args.checkpoint_mb * 1e6 / 4))}  # float32
    buffer = io.BytesIO()
    torch.save(template, buffer)
    stats["checkpoint_mb"] = buffer.tell() / 1e6
    begun.set()  # the load begins: a fault is timed from here, not from this process' imports
    threads = [threading.Thread(target=lifecycle, args=(i, args, uri, spool, template, stats)) for i in ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    Path(out).write_text(json.dumps(stats))


# What a trainer logs every update (curiosity/schema.py), less the per-family episode extras.
METRICS = (*schema.LEARN_METRICS, schema.PERF_SPS, schema.PERF_ROLLOUT_S, schema.PERF_ENV_S, schema.EXT_ROLLOUT_REWARD,
           schema.EXT_RETURN_MEAN, schema.EXT_RETURN_RECENT, schema.EXT_RETURN_BEST, schema.EXT_LENGTH_MEAN,
           schema.EXT_EPISODES)  # fmt: skip


class Server:
    """The load's mlflow server, on one port and one database: `restart(down_s)` kills it as a crash
    does (SIGKILL: no request it serves is answered) and starts it again."""

    def __init__(self, db: str, root: Path, workers: int, proxied: bool):
        from tests.servers import free_port

        self.db, self.root, self.workers, self.proxied, self.port = db, root, workers, proxied, free_port()
        self.running = contextlib.ExitStack()
        self.start()

    def start(self) -> None:
        from tests.servers import mlflow_server

        server = mlflow_server(self.db, self.root / "artifacts", self.port, signal.SIGKILL, self.workers, self.proxied)
        self.uri = self.running.enter_context(server)
        self.pgid = self.uri.pgid

    def restart(self, down_s: float) -> None:
        self.running.close()
        time.sleep(down_s)
        self.start()


@contextlib.contextmanager
def store(args: argparse.Namespace, root: Path):
    """(tracking URI, database URI, server CPU, database CPU, the Fault or None) of a new store of the
    kind asked for, --fault injected into it --fault-at seconds into the load, for --fault-s seconds."""
    from tests.servers import postgres

    if args.store == "sqlite":
        from curiosity.run.store import prepare_experiment

        uri = f"sqlite:///{root / 'mlflow.db'}"
        prepare_experiment(uri, "load")
        yield uri, uri, None, None, None
        return
    with postgres() as db:
        server = Server(db, root, args.workers, args.artifacts == "proxied")
        fault = None
        try:
            if args.fault:
                fault = Fault(server.restart if args.fault == "server" else db.restart, args.fault_at, args.fault_s)
            yield server.uri, db, CpuShare(lambda: processes(server.pgid, None)), CpuShare(
                lambda: processes(None, "postgres")), fault  # fmt: skip
        finally:
            if fault is not None:
                fault.cancelled.set()
                fault.thread.join()
            server.running.close()


def main(argv=None) -> dict:
    args = parse(argv)
    procs = args.runs if args.store == "sqlite" else min(args.procs, args.runs)
    root = Path(tempfile.mkdtemp(prefix="curiosity-load-"))  # the store holds each run's newest two checkpoints
    spawn = multiprocessing.get_context("spawn")
    with contextlib.ExitStack() as cleanup:
        cleanup.callback(shutil.rmtree, root, ignore_errors=True)
        uri, db_uri, server_cpu, db_cpu, fault = cleanup.enter_context(store(args, root))
        start = time.monotonic()
        outs = [root / f"stats-{p}.json" for p in range(procs)]
        begun = fault.begun if fault else spawn.Event()
        workers = [spawn.Process(target=worker, args=(list(range(p, args.runs, procs)), args, uri, str(root / "spool"),
                                                       str(outs[p]), begun)) for p in range(procs)]  # fmt: skip
        for w in workers:
            w.start()
        io = IoStall()
        driver_cpu = CpuShare(lambda: {w.pid for w in workers if w.pid})  # the clients, standing in for K machines
        deadline = start + args.timeout_minutes * 60
        for w in workers:
            w.join(max(1.0, deadline - time.monotonic()))
            if w.is_alive():
                w.kill()
        wall = time.monotonic() - start
        cpu = {"server_cpu": server_cpu.share() if server_cpu else None, "db_cpu": db_cpu.share() if db_cpu else None,
               "clients_cpu": driver_cpu.share(), "io_stalled": io.share()}  # fmt: skip
        stats = merge([json.loads(o.read_text()) for o in outs if o.exists()])
        if fault is not None:
            fault.over()  # runs that all failed before the store came back: it is read once it is back
        found = read_back(db_uri, METRICS, args.updates, args.runs)
    workers_, artifacts = (args.workers, args.artifacts) if args.store == "server" else (None, None)
    result = {"store": args.store, "runs": args.runs, "procs": procs, "workers": workers_, "artifacts": artifacts,
              "updates": args.updates,
              "update_s": args.update_s, "checkpoint_minutes": args.checkpoint_minutes,
              "lease_seconds": args.lease_seconds, "fault": args.fault, "fault_at": args.fault_at,
              "fault_s": args.fault_s, "wall_s": wall, **found, **cpu, **outcome(stats)}  # fmt: skip
    print(report(result))
    return result


def record(result: dict, note: str) -> None:
    """Append the run to benchmarks/results.jsonl as a `store_load` entry (the throughput table skips it)."""
    import results

    entry = {"benchmark": "store_load", "when": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
             "settings": {k: result[k] for k in SETTINGS}, "machine": results.machine("cpu"),
             "command": f"python benchmarks/store_load.py {' '.join(sys.argv[1:])}", "note": note,
             "rows": [result]}  # fmt: skip
    with open(results.DATA, "a") as handle:
        handle.write(json.dumps(entry) + "\n")
    results.RESULTS.write_text(results.render(results.entries()))


if __name__ == "__main__":
    arguments = parse()
    outcome_ = main()
    if not arguments.no_record:
        record(outcome_, arguments.note)
