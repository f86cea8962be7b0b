"""The processes of one run: started by torchrun, srun or `distributed.procs=N`, joined into one world.

torchrun (and torch's elastic launcher, which `distributed.procs=N` calls in-process, so the README's
own command trains on N processes) sets RANK, WORLD_SIZE, MASTER_ADDR and MASTER_PORT; srun sets
SLURM's variables, which submitit's TorchDistributedEnvironment turns into the same. Each rank is
one process of the same run (docs/distributed.md); rank 0 alone talks to the store (trainer.py).
"""

from __future__ import annotations

import ctypes
import datetime
import logging
import os
import pickle
import signal
import sys
import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Literal, TypeVar, overload

import torch
from torch import distributed as dist

from curiosity.algo.world import SOLO, RankLost, World, collective
from curiosity.config import Config
from curiosity.process import launched_ranks
from curiosity.run.device import resolve_device
from curiosity.run.errors import Outcome, Preempted, how_it_stops

log = logging.getLogger(__name__)

T = TypeVar("T")


def join(cfg: Config) -> World:
    """This process' place in the run: SOLO, or a rank of the process group the launcher started."""
    if launched_ranks() == 1:
        return SOLO
    if "WORLD_SIZE" not in os.environ:  # srun: SLURM's variables in the names torch reads (MASTER_ADDR kept if set)
        from submitit.helpers import TorchDistributedEnvironment

        slurm = TorchDistributedEnvironment()
        for key, value in {"MASTER_ADDR": slurm.master_addr, "MASTER_PORT": slurm.master_port, "RANK": slurm.rank,
                           "WORLD_SIZE": slurm.world_size, "LOCAL_RANK": slurm.local_rank,
                           "LOCAL_WORLD_SIZE": slurm.local_world_size}.items():  # fmt: skip
            os.environ.setdefault(key, str(value))
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    device = resolve_device(cfg.device, local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    backend = "nccl" if device.type == "cuda" else "gloo"
    with collective("starting the process group"):
        dist.init_process_group(backend, timeout=datetime.timedelta(seconds=cfg.distributed.timeout_s))
    world = World(dist.get_rank(), dist.get_world_size())
    name_process(f"curiosity:r{world.rank}")
    if not world.leader:  # the leader's log is the run's; the others would repeat every line of it
        logging.getLogger("curiosity").setLevel(logging.WARNING)
    return world


def name_process(name: str) -> None:
    """The name `ps` and `top` show (and /proc/<pid>/comm): which process is which rank of a run."""
    try:
        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME (Linux; elsewhere it fails quietly)
    except (OSError, AttributeError):
        pass


def leave(world: World) -> None:
    if world.size > 1 and dist.is_initialized():
        dist.destroy_process_group()


@overload
def leader_does(world: World, fn: Callable[[], T], share: Literal[True]) -> T: ...


@overload
def leader_does(world: World, fn: Callable[[], T], share: Literal[False] = False) -> T | None: ...


def leader_does(world: World, fn: Callable[[], T], share: bool = False) -> T | None:
    """fn() on rank 0 alone, its error raised on every rank; its result on rank 0, and everywhere if `share`
    (None on the other ranks otherwise)."""
    if world.size == 1:
        return fn()
    result, error = None, None
    if world.leader:
        try:
            result = fn()
        except Exception as err:
            error = err
    shared, shared_error = world.from_leader((result if share else None, portable(error)))
    if world.leader and error is not None:
        raise error
    if shared_error is not None:
        raise shared_error
    return result if world.leader else shared


def portable(err: Exception | None) -> Exception | None:
    """The error as it can travel to the other ranks: itself if it pickles, else its message."""
    if err is None:
        return None
    try:
        pickle.dumps(err)
        return err
    except Exception:
        return RuntimeError(f"{type(err).__name__}: {err}")


def spawn(cfg: Config, parent_run_id: str | None, train: Callable) -> Outcome:
    """distributed.procs=N: N processes on this machine, started as torchrun --standalone would, one run."""
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    procs = cfg.distributed.procs
    launch = LaunchConfig(min_nodes=1, max_nodes=1, nproc_per_node=procs, rdzv_backend="c10d",
                          rdzv_endpoint="127.0.0.1:0", run_id=f"curiosity-{os.getpid()}", max_restarts=0,
                          monitor_interval=0.5, start_method="spawn")  # fmt: skip
    # Each process is one rank of this machine's share: the threads and env workers split N ways.
    one = replace(cfg, distributed=replace(cfg.distributed, procs=1), threads=max(1, cfg.threads // procs),
                  env_workers=max(0, cfg.env_workers // procs) if cfg.env_workers > 0 else cfg.env_workers)  # fmt: skip
    log_file = next((h.baseFilename for h in logging.getLogger().handlers if isinstance(h, logging.FileHandler)), None)
    with tempfile.TemporaryDirectory(prefix="curiosity-stops-") as stops:
        try:
            return elastic_launch(launch, spawned_rank)(one, parent_run_id, train, log_file, stops)[0]
        except SignalException as err:  # the launcher's own SIGTERM: it passed it on, and rank 0 checkpointed
            raise Preempted(
                f"{signal.Signals(err.sigval).name}: preempted; resumable from its last checkpoint"
            ) from None
        except ChildFailedError as err:
            stop = rank_stop(stops, 0)
            if stop is None or any(f.exitcode < 0 for f in err.failures.values()):  # a signal killed a rank
                raise RankLost(f"rank lost: {failure(err)}; run the same command again: it resumes from the last "
                               "checkpoint") from None  # fmt: skip
            raise stop from None  # rank 0's own words: preempted, a lost peer, bad input, ...


def failure(err) -> str:
    """Which rank ended, and how: one a signal killed if any (the others stopped because of it), by name."""
    rank, info = min(err.failures.items(), key=lambda kv: (kv[1].exitcode >= 0, kv[1].timestamp))
    how = (f"ended by {signal.Signals(-info.exitcode).name}" if info.exitcode < 0
           else f"exited with status {info.exitcode}")  # fmt: skip
    return f"rank {rank} (pid {info.pid}) {how}"


def rank_stop(stops: str, rank: int) -> BaseException | None:
    path = Path(stops) / f"rank{rank}.stop"
    return pickle.loads(path.read_bytes()) if path.exists() else None


def spawned_rank(cfg: Config, parent_run_id: str | None, train: Callable, log_file: str | None, stops: str):
    """One rank that distributed.procs started: its log like the launcher's, its result returned.

    A stop (a signal, a lost rank, bad input) is written to `stops` for the launcher and the process
    exits with the stop's status at once: returning would wait for the launcher to read the result,
    which it never does once a rank failed or it is shutting down (it then kills the rank after 30 s).
    """
    from curiosity import process

    process.configure()
    handlers: list[logging.Handler] = [logging.StreamHandler()]
    if log_file is not None and os.environ.get("RANK") == "0":
        handlers.append(logging.FileHandler(log_file))
    logging.basicConfig(level=logging.INFO, handlers=handlers,
                        format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")  # fmt: skip
    try:
        return train(cfg, parent_run_id)
    except BaseException as err:
        stop = how_it_stops(err)
        if stop is None:
            raise  # a bug: its traceback is in this rank's log, and the launcher reports it
        sent = portable(err) if isinstance(err, Exception) else type(err)(*err.args)  # without submitit's handler
        (Path(stops) / f"rank{os.environ.get('RANK', 0)}.stop").write_bytes(pickle.dumps(sent))
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(stop.exit_code)
