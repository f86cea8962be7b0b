"""Training throughput against the hardware ceiling, per feature space.

    python benchmarks/throughput.py                        # the paper's settings on Breakout, fp32 and bf16
    python benchmarks/throughput.py --feats rf --precision fp32 --num-envs 32
    python benchmarks/throughput.py --storage --numerics   # also the 2048-env storage figure and the bf16 check
    python benchmarks/throughput.py --env mario --feats rf --num-envs 64   # Super Mario Bros 1-1 (or pong2p)
    python benchmarks/throughput.py --env maze --feats rf --num-envs 32 --num-steps 512 --epochs 8   # the 3-D maze
    python benchmarks/throughput.py --env juggling --feats rf,idf --num-envs 32 --epochs 6   # Juggling (or ant)
    python benchmarks/throughput.py --quick                # seconds; what the test runs

For each feat (each in a fresh process, so peak memory is its own), after one warm-up update:
  end-to-end   agent steps per second of full updates (rollout, reward, optimisation), as trained;
  ceiling      the same work's parts timed alone -- env stepping with random actions at the same env
               count, policy inference at the rollout batch size, the intrinsic reward (with
               normalisation and GAE), the optimisation epochs -- as agent steps per update divided
               by the sum of the parts' times;
  ratio        end-to-end / ceiling; and peak memory (resident set of the trainer and its env workers);
  of env-only  end-to-end / env-only stepping: the share of the emulator's own speed training keeps.
The table is printed and appended to benchmarks/RESULTS.md with the machine it ran on.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from curiosity import process  # noqa: E402

process.configure()  # before torch: the allocator's huge pages and malloc mode, as run.py does

RESULTS = Path(__file__).with_name("RESULTS.md")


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


def env_config(args):
    from curiosity.config import AntConfig, AtariConfig, JugglingConfig, MarioConfig, MazeConfig, Pong2PConfig

    configs = {"atari": lambda: AtariConfig(game=args.game), "mario": lambda: MarioConfig(level=args.level),
               "pong2p": Pong2PConfig, "maze": MazeConfig, "juggling": JugglingConfig, "ant": AntConfig}  # fmt: skip
    if args.env not in configs:
        raise SystemExit(f"--env {args.env!r}: choose one of {', '.join(configs)}")
    return configs[args.env]()


def env_label(args) -> str:
    labels = {"atari": args.game, "mario": f"Mario-{args.level}", "pong2p": "Pong2P", "maze": "Maze"}
    return labels.get(args.env, args.env.capitalize())


def torch_setup(args):
    """Threads, seed and TF32 as the trainer sets them; returns the device."""
    import torch

    from curiosity.trainer import resolve_device, set_tf32

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    set_tf32(args.tf32)
    return resolve_device(args.device)


def measure(args) -> dict:
    """One feat at one precision: end-to-end SPS, each part alone, the ceiling, peak memory."""
    import numpy as np
    import torch

    from curiosity.agent import Agent
    from curiosity.config import AgentConfig, Feat, FeatConfig
    from curiosity.envs import env_fn, make_vec_env, random_agent_obs_stats
    from curiosity.ppo import learn, make_optimizer
    from curiosity.reward import RewardNormalizer
    from curiosity.rollout import RolloutCollector

    device = torch_setup(args)
    env_cfg = env_config(args)
    cfg = AgentConfig(update_epochs=args.epochs, num_minibatches=args.minibatches)
    batch = args.num_envs * args.num_steps
    lumps = [make_vec_env(env_cfg, [int(s) for s in part], args.workers)
             for part in np.array_split(np.arange(args.num_envs), args.lumps)]  # fmt: skip
    venv = lumps[0]
    try:
        mean, std = random_agent_obs_stats(env_fn(env_cfg), 500, 0)
        agent = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind=Feat(args.feat)), mean, std,
                      bf16=args.precision == "bf16").to(device)  # fmt: skip
        optimizer = make_optimizer(agent, cfg.lr)
        norm = RewardNormalizer(cfg.gamma)
        rng = np.random.default_rng(0)
        collector = RolloutCollector(lumps, args.num_steps, device)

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
        parts = time_parts(args, lumps, agent, sync)
        # learn() times its own two phases (its .item() calls synchronise a GPU before each reading).
        metrics = learn(agent, optimizer, norm, rollout, cfg, rng)
        parts["reward"], parts["optimisation"] = metrics["perf/reward_s"], metrics["perf/update_s"]

        ceiling = batch / sum(parts.values())
        pids = [os.getpid(), *(p.pid for lump in lumps for p in lump._procs)]
        memory = peak_rss_mb(pids)
        gpu_mb = torch.cuda.max_memory_allocated() / 2**20 if device.type == "cuda" else 0.0
    finally:
        for lump in lumps:
            lump.close()
    return {
        "feat": args.feat, "precision": args.precision, "e2e_sps": e2e, "ceiling_sps": ceiling,
        "ratio": e2e / ceiling, "parts_s": parts, "peak_rss_mb": memory, "peak_gpu_mb": gpu_mb,
        "env_only_sps": batch / parts["env"], "lumps": args.lumps,
    }  # fmt: skip


def time_parts(args, lumps, agent, sync) -> dict[str, float]:
    """Seconds of one rollout's env steps alone (random actions) and of its policy passes alone."""
    import numpy as np
    import torch

    parts = {}
    actions = np.random.default_rng(1)
    start = time.perf_counter()
    for _ in range(args.num_steps):
        for lump in lumps:
            lump.step_async(actions.integers(0, lump.num_actions, lump.num_envs))
        for lump in lumps:
            lump.step_wait()
    parts["env"] = time.perf_counter() - start

    device = next(agent.parameters()).device
    obs = torch.from_numpy(np.concatenate([lump.obs for lump in lumps])).to(device)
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


def storage(num_envs: int = 2048, num_steps: int = 128) -> dict:
    """Allocate (and touch) one rollout's buffers at the Mario scaling experiment's 2048 envs."""
    import torch

    from curiosity.validation import rollout_bytes

    k, h, w = 4, 84, 84
    frames = torch.ones((num_envs, num_steps + k, h, w), dtype=torch.uint8)  # touched: the pages are real
    stored = rollout_bytes(num_envs, num_steps, (k, h, w))
    unique = num_envs * num_steps * h * w
    del frames
    return {"num_envs": num_envs, "num_steps": num_steps, "stored_gb": stored / 1e9, "unique_gb": unique / 1e9,
            "ratio": stored / unique, "full_stacks_gb": num_envs * num_steps * k * h * w / 1e9}  # fmt: skip


def numerics(args, num_envs: int = 16, num_steps: int = 64) -> dict:
    """bf16 against fp32 on the same rollout and weights: intrinsic rewards and the first minibatch's losses."""
    import numpy as np
    import torch

    from curiosity.agent import Agent, RandomAgent
    from curiosity.config import AgentConfig, Feat, FeatConfig
    from curiosity.envs import env_fn, make_vec_env, random_agent_obs_stats
    from curiosity.ppo import ppo_losses
    from curiosity.reward import intrinsic_reward
    from curiosity.rollout import RolloutCollector

    torch.set_num_threads(args.threads)
    env_cfg = env_config(args)
    out = {}
    with make_vec_env(env_cfg, list(range(num_envs)), 0) as venv:
        rollout = RolloutCollector(venv, num_steps, torch.device("cpu")).collect(RandomAgent(venv.action_heads))
        mean, std = random_agent_obs_stats(env_fn(env_cfg), 500, 0)
    for feat in args.feats:
        torch.manual_seed(0)
        agent = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind=Feat(feat)), mean, std)
        results = {}
        for bf16 in (False, True):
            agent.bf16 = bf16
            torch.manual_seed(1)
            with torch.no_grad():
                reward = intrinsic_reward(agent, rollout).rewards
                batch = next(rollout.minibatches(2))
                x = agent.normalise(batch.stacks)
                n = 2 * rollout.num_steps
                actions = batch.actions
                with agent.autocast():
                    logits, values = agent.policy(x[:n])
                    enc, enc_next = agent.encode(x, 2, rollout.num_steps)
                    torch.manual_seed(2)
                    aux = agent.features.aux_loss(enc, enc_next, actions, x[:n]).mean().float()
                    dyn = agent.dynamics_error(enc.features, enc_next.features, actions).mean()
                adv = torch.linspace(-1, 1, n)
                losses = ppo_losses(agent.heads, logits.float(), values.float(), actions, batch.logp * 0 - 1.0,
                                    adv, torch.zeros(n), AgentConfig().clip_coef)  # fmt: skip
            results[bf16] = {"reward": reward, "policy": losses["policy"], "value": losses["value"],
                             "entropy": losses["entropy"], "aux": aux, "dynamics": dyn}  # fmt: skip
        fp, bf = results[False], results[True]
        rel = {k: (abs(bf[k] - fp[k]).mean() / fp[k].abs().mean().clamp_min(1e-12)).item() for k in fp}
        corr = np.corrcoef(fp["reward"].flatten().numpy(), bf["reward"].flatten().numpy())[0, 1]
        out[feat] = {"rel_diff": rel, "reward_corr": float(corr)}
    return out


def machine(device: str) -> dict:
    import torch

    cpu = "unknown"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    flags = Path("/proc/cpuinfo").read_text()
    gpu = torch.cuda.get_device_name(0) if device != "cpu" and torch.cuda.is_available() else "none"
    return {"cpu": cpu, "cores": len(os.sched_getaffinity(0)), "amx": "amx_bf16" in flags, "gpu": gpu,
            "torch": torch.__version__, "python": platform.python_version()}  # fmt: skip


def table(rows: list[dict], lumps: bool = False) -> str:
    """The benchmark's table; `lumps` adds a first column with each row's env_lumps."""
    head = (
        "| feat | precision | end-to-end SPS | ceiling SPS | ratio | env | policy | reward | optimisation "
        "| env-only SPS | of env-only | peak RSS MB |"
    )
    lines = [("| lumps " if lumps else "") + head, "|" + "---|" * (12 + lumps)]
    for r in rows:
        p = r["parts_s"]
        lines.append(
            (f"| {r['lumps']} " if lumps else "")
            + f"| {r['feat']} | {r['precision']} | {r['e2e_sps']:.0f} | {r['ceiling_sps']:.0f} | {r['ratio']:.2f} | "
            f"{p['env']:.2f} s | {p['policy']:.2f} s | {p['reward']:.2f} s | {p['optimisation']:.2f} s | "
            f"{r['env_only_sps']:.0f} | {r['e2e_sps'] / r['env_only_sps']:.2f} | {r['peak_rss_mb']:.0f} |"
        )
    return "\n".join(lines)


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
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)), help="env worker processes")
    parser.add_argument("--lumps", type=int, default=1, help="env lumps stepped in turn (env_lumps)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--tf32", action="store_true", help="allow TF32 on GPUs (tf32=true; off as in training)")
    parser.add_argument("--storage", action="store_true", help="also allocate one rollout at 2048 envs x 128 steps")
    parser.add_argument("--numerics", action="store_true", help="also compare bf16 with fp32 on one batch")
    parser.add_argument("--quick", action="store_true", help="tiny settings, seconds: checks the harness")
    parser.add_argument("--no-append", action="store_true", help=f"do not append to {RESULTS.name}")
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
        args.feat, args.precision = args.one.split(",")
        print("RESULT " + json.dumps(measure(args)), flush=True)
        return

    rows = measure_each(args)
    info = machine(args.device)
    settings = (f"{env_label(args)}, {args.num_envs} envs x {args.num_steps} steps, {args.epochs} epochs x "
                f"{args.minibatches} minibatches, {args.threads} torch threads, {args.workers} env workers"
                f"{f' x {args.lumps} lumps' if args.lumps > 1 else ''}, device {args.device}"
                f"{', TF32 allowed' if args.tf32 else ''}, malloc {process.MALLOC}")  # fmt: skip
    text = [table(rows)]
    if args.storage:
        s = storage()
        text.append(
            f"\nStorage at {s['num_envs']} envs x {s['num_steps']} steps: {s['stored_gb']:.2f} GB allocated for "
            f"{s['unique_gb']:.2f} GB of unique frames (ratio {s['ratio']:.3f}; full frame stacks would be "
            f"{s['full_stacks_gb']:.2f} GB)."
        )
    if args.numerics:
        args.feats = args.feats.split(",")
        for feat, r in numerics(args).items():
            rel = ", ".join(f"{k} {v:.2%}" for k, v in r["rel_diff"].items())
            text.append(
                f"\nbf16 vs fp32, {feat}: mean relative difference {rel}; reward correlation {r['reward_corr']:.4f}"
            )
    report = "\n".join(text)
    print(f"\n{settings}\n{info}\n\n{report}")
    if not args.no_append:
        append_results(settings, info, report, args.note)
        print(f"\nappended to {RESULTS}")


def measure_each(args, lumps: bool = False) -> list[dict]:
    """One child process per (feat, precision), so each row's peak memory is its own."""
    rows = []
    settings = ["--env", args.env, "--game", args.game, "--level", args.level, "--device", args.device]
    for name in ("num_envs", "num_steps", "epochs", "minibatches", "updates", "threads", "workers", "lumps"):
        settings += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
    for feat in args.feats.split(","):
        for precision in args.precision.split(","):
            tf32 = ["--tf32"] if args.tf32 else []
            cmd = [sys.executable, __file__, *settings, *tf32, "--one", f"{feat},{precision}"]
            out = subprocess.run(cmd, capture_output=True, text=True)
            line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")), None)
            if line is None:
                raise SystemExit(f"{feat}/{precision} failed:\n{out.stderr[-3000:]}")
            rows.append(json.loads(line[len("RESULT ") :]))
            print(table(rows[-1:], lumps).splitlines()[-1], flush=True)  # each row as it comes: hours at paper settings
    return rows


def append_results(settings: str, info: dict, report: str, note: str, command: str = "") -> None:
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    with open(RESULTS, "a") as handle:
        handle.write(f"\n## {stamp}: {settings}\n\n")
        handle.write(f"Machine: {info['cpu']}, {info['cores']} cores (AMX-BF16: {info['amx']}), "
                     f"GPU: {info['gpu']}, torch {info['torch']}, Python {info['python']}.  \n")  # fmt: skip
        command = command or f"python benchmarks/{Path(__file__).name} {shlex.join(sys.argv[1:])}"
        handle.write(f"Command: `{command}`  \n")
        if note:
            handle.write(f"Note: {note}\n")
        handle.write(f"\n{report}\n")


if __name__ == "__main__":
    main()
