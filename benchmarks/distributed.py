"""One run's throughput at 1 and at 2 ranks on this machine, and the time its ranks spend in collectives.

    python benchmarks/distributed.py                          # Breakout, rf, 16 envs x 128 steps, ranks 1 and 2
    python benchmarks/distributed.py --ranks 1,2 --num-envs 32 --updates 4 --note "..."
    python benchmarks/distributed.py --quick                  # seconds; what the test runs
    python benchmarks/distributed.py --device cuda --num-envs 128   # NCCL, a GPU per rank (benchmarks/gpu_check.sh)

Every world size trains the same run: the same total envs and the machine's cores split between the
ranks (a rank of N takes cores / N torch threads and steps num_envs / N envs in its process, Atari on
ale-py's vector env). Each rank collects and learns as the trainer does (curiosity/algo/ppo.py's
`learn` with its world); after one warm-up update:
  SPS          agent steps per second of the whole run (every rank's envs);
  update s     the wall time of one update (rollout, reward, optimisation);
  comm s       of which rank 0 spent inside collectives (the gradient all-reduces, the statistics, the
               gathers): transfer time plus the wait for the slower rank, per update;
Ranks talk over gloo on 127.0.0.1 (NCCL with --device cuda, rank i on GPU i). The table is printed
and appended to benchmarks/results.jsonl.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from curiosity.algo.world import World  # noqa: E402  (torch-light: the rank processes import the rest)

TIMED = ("sum", "average_gradients", "gather", "from_leader", "broadcast_module")


@dataclass(frozen=True)
class TimedWorld(World):
    """A world that counts the seconds its collectives take (the mean and the like go through `sum`)."""

    spent: list = field(default_factory=lambda: [0.0], compare=False)


def _timed(name: str):
    def method(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return getattr(World, name)(self, *args, **kwargs)
        finally:
            self.spent[0] += time.perf_counter() - start

    return method


for _name in TIMED:
    setattr(TimedWorld, _name, _timed(_name))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rank_main(rank: int, size: int, port: int, args: argparse.Namespace, out) -> None:
    import numpy as np
    import torch
    from torch import distributed as dist

    from curiosity import process
    from curiosity.algo.agent import Agent
    from curiosity.algo.ppo import learn, make_optimizer
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import action_heads, env_fn, make_vec_env
    from curiosity.envs.atari import AtariConfig

    process.configure()
    device = torch.device("cuda", rank) if args.device == "cuda" else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if size > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", init_method=f"tcp://127.0.0.1:{port}",
                                rank=rank, world_size=size, timeout=datetime.timedelta(seconds=300))  # fmt: skip
    cores = len(os.sched_getaffinity(0))
    torch.set_num_threads(max(1, cores // size))
    world = TimedWorld(rank, size)
    env_cfg = AtariConfig(game=args.game)
    probe = env_fn(env_cfg)()
    shape, heads = probe.observation_space.shape, action_heads(probe)
    probe.close()
    torch.manual_seed(args.seed + 1000 * rank)
    agent = Agent(shape, heads, FeatConfig(kind=args.feat), np.full(shape, 100.0, np.float32), 50.0).to(device)
    world.broadcast_module(agent)
    cfg = AgentConfig(update_epochs=args.epochs, num_minibatches=args.minibatches)
    optimizer, norm, rng = make_optimizer(agent, cfg.lr), RewardNormalizer(cfg.gamma), np.random.default_rng(rank)
    seeds = list(range(args.num_envs))[world.share(args.num_envs)]
    envs = make_vec_env(env_cfg, seeds, max(1, cores // size))
    collector = RolloutCollector(envs, args.num_steps, device)
    walls, comms = [], []
    for _ in range(args.updates + 1):  # the first is a warm-up
        world.spent[0] = 0.0
        start = time.perf_counter()
        learn(agent, optimizer, norm, collector.collect(agent), cfg, rng, world)
        walls.append(time.perf_counter() - start)
        comms.append(world.spent[0])
    envs.close()
    if rank == 0:
        out.put({"walls": walls[1:], "comms": comms[1:]})
    if size > 1:
        dist.destroy_process_group()


def measure(size: int, args: argparse.Namespace) -> dict:
    from torch import multiprocessing as mp

    ctx = mp.get_context("spawn")
    out = ctx.SimpleQueue()
    mp.start_processes(rank_main, args=(size, free_port(), args, out), nprocs=size, join=True, start_method="spawn")
    got = out.get()
    update_s = sum(got["walls"]) / len(got["walls"])
    comm_s = sum(got["comms"]) / len(got["comms"])
    threads = max(1, len(os.sched_getaffinity(0)) // size)
    return {"ranks": size, "envs_per_rank": args.num_envs // size, "threads_per_rank": threads,
            "sps": args.num_envs * args.num_steps / update_s, "update_s": update_s, "comm_s": comm_s,
            "comm_share": comm_s / update_s}  # fmt: skip


def record(args: argparse.Namespace, rows: list[dict]) -> None:
    """Append the run to benchmarks/results.jsonl as a `distributed` entry (the throughput table skips it)."""
    import results

    entry = {"benchmark": "distributed", "when": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
             "settings": {k: v for k, v in vars(args).items() if k not in ("quick", "note")},
             "machine": results.machine(args.device),
             "command": f"python benchmarks/distributed.py {' '.join(sys.argv[1:])}",
             "note": args.note, "rows": rows}  # fmt: skip
    with open(results.DATA, "a") as handle:
        handle.write(json.dumps(entry) + "\n")
    results.RESULTS.write_text(results.render(results.entries()))


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ranks", default="1,2")
    p.add_argument("--game", default="Breakout")
    p.add_argument("--feat", default="rf")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--num-steps", type=int, default=128)
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--quick", action="store_true", help="4 envs x 16 steps, 1 update, not recorded")
    p.add_argument("--note", default="")
    args = p.parse_args(argv)
    if args.quick:
        args.num_envs, args.num_steps, args.epochs, args.minibatches, args.updates = 4, 16, 1, 2, 1
    return args


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse(argv)
    if args.device == "cuda":
        import torch

        wanted = max(int(n) for n in args.ranks.split(","))
        if torch.cuda.device_count() < wanted:
            raise SystemExit(f"--device cuda --ranks {args.ranks}: {wanted} ranks need {wanted} GPUs, this machine "
                             f"has {torch.cuda.device_count()}")  # fmt: skip
    rows = [measure(int(n), args) for n in args.ranks.split(",")]
    import results

    print(results.distributed_table(rows))
    if not args.quick:
        record(args, rows)
    return rows


if __name__ == "__main__":
    main()
