"""Training throughput against the hardware ceiling, per feature space.

    python benchmarks/throughput.py                        # the paper's settings on Breakout, fp32 and bf16
    python benchmarks/throughput.py --feats rf --precision fp32 --num-envs 32
    python benchmarks/throughput.py --storage --numerics   # also the 2048-env storage figure and the bf16 check
    python benchmarks/throughput.py --env mario --feats rf --num-envs 64   # Super Mario Bros 1-1 (or pong2p)
    python benchmarks/throughput.py --env maze --feats rf --num-envs 32 --num-steps 512 --epochs 8   # the 3-D maze
    python benchmarks/throughput.py --env juggling --feats rf,idf --num-envs 32 --epochs 6   # Juggling (or ant)
    python benchmarks/throughput.py --feats rf --precision fp32 --backend vector,python   # Atari's two backends
    python benchmarks/throughput.py --quick                # seconds; what the test runs

For each feat (each in a fresh process, so peak memory is its own), after one warm-up update:
  end-to-end   agent steps per second of full updates (rollout, reward, optimisation), as trained;
  ceiling      the same work's parts timed alone -- env stepping with random actions at the same env
               count, policy inference at the rollout batch size, the intrinsic reward (with
               normalisation and GAE), the optimisation epochs -- as agent steps per update divided
               by the sum of the parts' times;
  ratio        end-to-end / ceiling; and peak memory (resident set of the trainer and its env workers);
  of env-only  end-to-end / env-only stepping: the share of the emulator's own speed training keeps.
The table is printed and recorded, with the machine it ran on, in benchmarks/results.jsonl (and
benchmarks/RESULTS.md, which benchmarks/results.py generates from it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from curiosity import process  # noqa: E402
from curiosity.schema import PERF_REWARD_S, PERF_UPDATE_S  # noqa: E402

process.configure()  # before torch: the allocator's huge pages and malloc mode, as run.py does

from numerics import numerics, storage  # noqa: E402 (benchmarks/: this script's directory is on sys.path)
from results import DATA, RESULTS, heading, machine, record, table  # noqa: E402


def peak_rss_mb(pids: list[int]) -> float:
    """Sum of the peak resident set (VmHWM) of these processes, in MB."""
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024


def env_config(args, backend: str = "auto"):
    """The env's config; `backend` is Atari's env.backend (the other families have one way to step)."""
    from curiosity.envs.ant import AntConfig
    from curiosity.envs.atari import AtariConfig
    from curiosity.envs.juggling import JugglingConfig
    from curiosity.envs.mario import MarioConfig
    from curiosity.envs.maze import MazeConfig
    from curiosity.envs.pong2p import Pong2PConfig

    configs = {"atari": lambda: AtariConfig(game=args.game, backend=backend),
               "mario": lambda: MarioConfig(level=args.level), "pong2p": Pong2PConfig, "maze": MazeConfig,
               "juggling": JugglingConfig, "ant": AntConfig}  # fmt: skip
    if args.env not in configs:
        raise SystemExit(f"--env {args.env!r}: choose one of {', '.join(configs)}")
    return configs[args.env]()


def env_label(args) -> str:
    labels = {"atari": args.game, "mario": f"Mario-{args.level}", "pong2p": "Pong2P", "maze": "Maze"}
    return labels.get(args.env, args.env.capitalize())


def torch_setup(args):
    """Threads, seed and TF32 as the trainer sets them; returns the device."""
    import torch

    from curiosity.run.device import resolve_device, set_tf32

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    set_tf32(args.tf32)
    return resolve_device(args.device)


def measure(args) -> dict:
    """One feat at one precision: end-to-end SPS, each part alone, the ceiling, peak memory."""
    import numpy as np
    import torch

    from curiosity.algo.agent import Agent
    from curiosity.algo.ppo import learn, make_optimizer
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import make_vec_env, random_agent_obs_stats
    from curiosity.envs.atari_vector import AtariVecEnv

    device = torch_setup(args)
    env_cfg = env_config(args, args.backend)
    cfg = AgentConfig(update_epochs=args.epochs, num_minibatches=args.minibatches)
    batch = args.num_envs * args.num_steps
    groups = [make_vec_env(env_cfg, [int(s) for s in part], args.workers)
              for part in np.array_split(np.arange(args.num_envs), args.env_groups)]  # fmt: skip
    venv = groups[0]
    try:
        mean, std = random_agent_obs_stats(env_cfg, 500, 0)
        agent = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind=args.feat), mean, std,
                      bf16=args.precision == "bf16").to(device)  # fmt: skip
        optimizer = make_optimizer(agent, cfg.lr)
        norm = RewardNormalizer(cfg.gamma)
        rng = np.random.default_rng(0)
        collector = RolloutCollector(groups, args.num_steps, device)

        def sync():
            if device.type == "cuda":
                torch.cuda.synchronize()

        learn(agent, optimizer, norm, collector.collect(agent), cfg, rng)  # warm-up
        sync()
        start = time.perf_counter()
        for _ in range(args.updates):
            rollout = collector.collect(agent)
            learn(agent, optimizer, norm, rollout, cfg, rng)
        sync()
        e2e = batch * args.updates / (time.perf_counter() - start)
        parts = time_parts(args, groups, agent, sync)
        # learn() times its own two phases (its .item() calls synchronise a GPU before each reading).
        metrics = learn(agent, optimizer, norm, rollout, cfg, rng)
        parts["reward"], parts["optimisation"] = metrics[PERF_REWARD_S], metrics[PERF_UPDATE_S]

        ceiling = batch / sum(parts.values())
        pids = [os.getpid(), *(p.pid for group in groups for p in group._procs)]
        memory = peak_rss_mb(pids)
        gpu_mb = torch.cuda.max_memory_allocated() / 2**20 if device.type == "cuda" else 0.0
    finally:
        for group in groups:
            group.close()
    return {
        "feat": args.feat, "precision": args.precision, "e2e_sps": e2e, "ceiling_sps": ceiling,
        "ratio": e2e / ceiling, "parts_s": parts, "peak_rss_mb": memory, "peak_gpu_mb": gpu_mb,
        "env_only_sps": batch / parts["env"], "env_groups": args.env_groups,
        "backend": "vector" if isinstance(venv, AtariVecEnv) else "python",
    }  # fmt: skip


def time_parts(args, groups, agent, sync) -> dict[str, float]:
    """Seconds of one rollout's env steps alone (random actions) and of its policy passes alone."""
    import numpy as np
    import torch

    parts = {}
    actions = np.random.default_rng(1)
    start = time.perf_counter()
    for _ in range(args.num_steps):
        for group in groups:
            group.step_async(actions.integers(0, group.num_actions, group.num_envs))
        for group in groups:
            group.step_wait()
    parts["env"] = time.perf_counter() - start

    device = next(agent.parameters()).device
    obs = torch.from_numpy(np.concatenate([group.obs for group in groups])).to(device)
    with torch.no_grad():
        sync()
        start = time.perf_counter()
        for _ in range(args.num_steps):
            with agent.autocast():
                logits, _ = agent.policy(agent.normalise(obs))
            agent.heads.sample(logits.float()).cpu()
        sync()
    parts["policy"] = time.perf_counter() - start
    return parts


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--feats", default="rf,idf,vae,pixels")
    parser.add_argument("--precision", default="fp32,bf16", help="fp32, bf16 or both (comma-separated)")
    parser.add_argument("--env", default="atari", help="atari, mario, pong2p, maze, juggling or ant")
    parser.add_argument("--game", default="Breakout", help="the ALE game (--env atari)")
    parser.add_argument("--level", default="1-1", help="the Mario level (--env mario)")
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--num-steps", type=int, default=128)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--minibatches", type=int, default=8)
    parser.add_argument("--updates", type=int, default=2, help="timed end-to-end updates after one warm-up")
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)),
                        help="env worker processes (the vector env's threads)")  # fmt: skip
    parser.add_argument("--backend", default="auto", help="Atari's env.backend: auto, vector or python; several "
                        "(comma-separated) give a row each")  # fmt: skip
    parser.add_argument("--env-groups", type=int, default=1, help="env groups stepped in turn (env_groups)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--tf32", action="store_true", help="allow TF32 on GPUs (tf32=true; off as in training)")
    parser.add_argument("--storage", action="store_true", help="also allocate one rollout at 2048 envs x 128 steps")
    parser.add_argument("--numerics", action="store_true", help="also compare bf16 with fp32 on one batch")
    parser.add_argument("--quick", action="store_true", help="tiny settings, seconds: checks the harness")
    parser.add_argument("--no-append", action="store_true", help=f"do not record it in {DATA.name}")
    parser.add_argument("--note", default="", help="a line to record with the table (what changed)")
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)  # internal: feat,precision in this process
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    env_config(args)  # a bad --env fails here, before any child process
    if args.quick:
        args.num_envs, args.num_steps, args.minibatches, args.updates, args.epochs = 8, 16, 4, 1, 1
        args.feats, args.precision = args.feats if args.feats != "rf,idf,vae,pixels" else "rf", "fp32"
    if args.one:
        args.feat, args.precision, args.backend = args.one.split(",")
        print("RESULT " + json.dumps(measure(args)), flush=True)
        return

    rows = measure_each(args)
    info = machine(args.device)
    settings = {"label": env_label(args), "num_envs": args.num_envs, "num_steps": args.num_steps, "epochs": args.epochs,
                "minibatches": args.minibatches, "threads": args.threads, "workers": args.workers,
                "env_groups": args.env_groups, "device": args.device, "tf32": args.tf32,
                "malloc": process.MALLOC}  # fmt: skip
    extra = []
    if args.storage:
        s = storage()
        extra.append(
            f"Storage at {s['num_envs']} envs x {s['num_steps']} steps: {s['stored_gb']:.2f} GB allocated for "
            f"{s['unique_gb']:.2f} GB of unique frames (ratio {s['ratio']:.3f}; full frame stacks would be "
            f"{s['full_stacks_gb']:.2f} GB)."
        )
    if args.numerics:
        checked = env_config(args, args.backend.split(",")[0])
        for feat, r in numerics(checked, args.feats.split(","), args.threads).items():
            rel = ", ".join(f"{k} {v:.2%}" for k, v in r["rel_diff"].items())
            corr = r["reward_corr"]
            extra.append(f"bf16 vs fp32, {feat}: mean relative difference {rel}; reward correlation {corr:.4f}")
    print(f"\n{heading(settings)}\n{info}\n\n{table(rows)}" + "".join(f"\n\n{line}" for line in extra))
    if not args.no_append:
        record(settings, info, rows, extra, args.note)
        print(f"\nrecorded in {DATA} (and {RESULTS}, generated from it)")


def measure_each(args, groups: bool = False) -> list[dict]:
    """One child process per (feat, precision), so each row's peak memory is its own."""
    rows = []
    settings = ["--env", args.env, "--game", args.game, "--level", args.level, "--device", args.device]
    for name in ("num_envs", "num_steps", "epochs", "minibatches", "updates", "threads", "workers", "env_groups"):
        settings += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
    feats, precisions = args.feats.split(","), args.precision.split(",")
    runs = [(f, p, b) for b in args.backend.split(",") for f in feats for p in precisions]
    for feat, precision, backend in runs:
        tf32 = ["--tf32"] if args.tf32 else []
        cmd = [sys.executable, __file__, *settings, *tf32, "--one", f"{feat},{precision},{backend}"]
        out = subprocess.run(cmd, capture_output=True, text=True)
        line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")), None)
        if line is None:
            raise SystemExit(f"{feat}/{precision}/{backend} failed:\n{out.stderr[-3000:]}")
        rows.append(json.loads(line[len("RESULT ") :]))
        print(table(rows[-1:], groups).splitlines()[-1], flush=True)  # each row as it comes: hours at paper settings
    return rows


if __name__ == "__main__":
    main()
