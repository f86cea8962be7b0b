"""The GPU check: training on the GPU agrees with the CPU, then how fast it runs. One results file.

    bash benchmarks/gpu_check.sh            # installs what it needs, then this; < 8 min on 1 GPU + 16 cores
    bash benchmarks/gpu_check.sh --quick    # CPU only, tiny settings: what CI runs so the check never rots

1. Lockstep training, per feat (rf, idf) and precision on the GPU (fp32, bf16): two learners start from
   the same seeded weights, one on the CPU in fp32 (the reference), one on the GPU; every update's
   rollout is collected once, by the CPU learner, and both learn from it (on its own device the GPU's
   sampling noise would give another trajectory, so a comparison of free runs says nothing). Each
   update's intrinsic reward, losses and returns, and the weights after the last update, must agree
   within the bf16 check's tolerance: 2 % mean relative difference.
2. Throughput: benchmarks/throughput.py's table for rf and idf at 128 envs x 128 steps with env_groups
   1 and 2, and end to end as a fraction of env-only stepping (target >= 0.70 on a GPU). On a GPU the
   table is also appended to benchmarks/RESULTS.md, where dry runs find per-GPU speeds.
Exits 1 when a lockstep comparison is out of tolerance.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys
from copy import deepcopy
from pathlib import Path

import results  # benchmarks/results.py and throughput.py: this script's directory is on sys.path
import throughput  # (importing it set the process up: curiosity.process.configure())

from curiosity import process
from curiosity.schema import (
    INT_REWARD_MEAN,
    INT_REWARD_STD,
    LOSS_AUX,
    LOSS_DYNAMICS,
    LOSS_ENTROPY,
    LOSS_VALUE,
    PPO_RETURN_MEAN,
)

TOLERANCE = 0.02  # the bf16 check's: mean relative difference
COMPARED = (INT_REWARD_MEAN, INT_REWARD_STD, LOSS_VALUE, LOSS_ENTROPY, LOSS_AUX, LOSS_DYNAMICS,
            PPO_RETURN_MEAN)  # fmt: skip
TARGET_OF_ENV_ONLY = 0.70


def on_device(rollout, device):
    """The same rollout with every tensor on `device`."""
    import torch

    moved = {f.name: getattr(rollout, f.name) for f in dataclasses.fields(rollout)}
    return dataclasses.replace(rollout, **{k: v.to(device) for k, v in moved.items() if isinstance(v, torch.Tensor)})


def relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), 1e-12)


def lockstep(args, feat: str, precision: str) -> dict:
    """Updates of a CPU fp32 learner and a `args.device` learner on the same rollouts; their differences."""
    import numpy as np
    import torch

    from curiosity.algo.agent import Agent
    from curiosity.algo.ppo import learn, make_optimizer
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import make_vec_env, random_agent_obs_stats

    device = throughput.torch_setup(args)
    cpu = torch.device("cpu")
    env_cfg = throughput.env_config(args)
    cfg = AgentConfig(update_epochs=args.epochs, num_minibatches=args.minibatches)
    with make_vec_env(env_cfg, list(range(args.num_envs)), args.workers) as venv:
        mean, std = random_agent_obs_stats(env_cfg, 500, 0)
        torch.manual_seed(0)
        reference = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind=feat), mean, std)
        candidate = deepcopy(reference).to(device)
        candidate.bf16 = precision == "bf16"
        learners = [
            (agent, make_optimizer(agent, cfg.lr),
             RewardNormalizer(cfg.gamma), np.random.default_rng(0))
            for agent in (reference, candidate)
        ]  # fmt: skip
        collector = RolloutCollector(venv, args.num_steps, cpu)
        updates = []
        for _ in range(args.updates):
            rollout = collector.collect(reference)
            (ref, opt, norm, rng), (cand, cand_opt, cand_norm, cand_rng) = learners
            ours = learn(ref, opt, norm, rollout, cfg, rng)
            theirs = learn(cand, cand_opt, cand_norm, on_device(rollout, device), cfg, cand_rng)
            updates.append({k: (ours[k], theirs[k], relative(ours[k], theirs[k])) for k in COMPARED})
        ref_params = torch.cat([p.detach().flatten() for p in reference.parameters()])
        cand_params = torch.cat([p.detach().float().flatten().to(cpu) for p in candidate.parameters()])
        weights = ((ref_params - cand_params).abs().mean() / ref_params.abs().mean()).item()
    worst = max([weights, *(rel for update in updates for _, _, rel in update.values())])
    return {"feat": feat, "precision": precision, "updates": updates, "weights": weights, "worst": worst}


def lockstep_table(runs: list[dict], device: str) -> str:
    head = "| feat | precision on " + device + " | update | " + " | ".join(COMPARED) + " | weights after |"
    lines = [head, "|" + "---|" * (len(COMPARED) + 4)]
    for r in runs:
        for i, update in enumerate(r["updates"], 1):
            cells = [f"{a:.4g} / {b:.4g} ({rel:.2%})" for a, b, rel in update.values()]
            last = f"{r['weights']:.3%}" if i == len(r["updates"]) else ""
            lines.append(f"| {r['feat']} | {r['precision']} | {i} | " + " | ".join(cells) + f" | {last} |")
    return "\n".join(lines)


def report(cli, device: str, check, settings: dict, runs: list[dict], rows: list[dict], info: dict) -> str:
    """The results file's text."""
    passed = all(r["worst"] <= TOLERANCE for r in runs)
    below = [r for r in rows if r["e2e_sps"] / r["env_only_sps"] < TARGET_OF_ENV_ONLY]
    lines = [
        f"# GPU check, {datetime.datetime.now():%Y-%m-%d %H:%M}{' (--quick: CPU, tiny settings)' if cli.quick else ''}",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores, GPU: {info['gpu']}, torch {info['torch']}, "
        f"Python {info['python']}.  ",
        f"Command: `bash benchmarks/gpu_check.sh{' --quick' if cli.quick else ''}`",
        "",
        f"## 1. Lockstep training: {device} against the CPU in fp32, same seed and rollouts",
        "",
        f"{check.num_envs} envs x {check.num_steps} steps, {check.epochs} epochs x {check.minibatches} minibatches, "
        f"{check.updates} updates. Each cell: CPU / {device} (relative difference); the last column: mean "
        "relative difference of all weights after the last update.",
        "",
        lockstep_table(runs, device),
        "",
        f"**{'PASS' if passed else 'FAIL'}**: worst relative difference "
        f"{max(r['worst'] for r in runs):.3%} (tolerance {TOLERANCE:.0%}, the bf16 check's).",
        "",
        f"## 2. Throughput: {results.heading(settings)}",
        "",
        results.table(rows, groups=True),
        "",
        f"Target on a GPU: end to end >= {TARGET_OF_ENV_ONLY:.2f} of env-only stepping; "
        + (f"{len(below)} of {len(rows)} rows below it" if below else "every row meets it")
        + (" (not a target at --quick's tiny settings on a CPU)." if cli.quick else "."),
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="CPU, tiny settings: checks the script itself")
    parser.add_argument("--out", type=Path, required=True, help="the results file (Markdown)")
    parser.add_argument("--precision", default="fp32,bf16")
    cli = parser.parse_args()
    import torch

    cores = len(os.sched_getaffinity(0))
    if not cli.quick and not torch.cuda.is_available():
        raise SystemExit("no CUDA device here (torch.cuda.is_available() is False); --quick runs the check on the CPU")
    device = "cuda" if torch.cuda.is_available() and not cli.quick else "cpu"
    big = not cli.quick
    args = argparse.Namespace(
        env="atari", game="Breakout", level="1-1", device=device, threads=cores, workers=cores, tf32=False,
        env_groups=1, minibatches=8 if big else 4, epochs=3 if big else 1, storage=False, numerics=False,
        backend="auto",
    )  # fmt: skip
    sizes = {"num_envs": 32, "num_steps": 128, "updates": 3} if big else {"num_envs": 8, "num_steps": 16, "updates": 2}
    check = argparse.Namespace(**vars(args), **sizes)
    # --quick checks the script, not the device: one feature's lockstep (rf; idf's extra loss is the same code path).
    feats = ("rf", "idf") if big else ("rf",)
    runs = [lockstep(check, feat, p) for feat in feats for p in cli.precision.split(",")]
    passed = all(r["worst"] <= TOLERANCE for r in runs)

    rows = []
    for groups in (1, 2):
        table = {"num_envs": 128, "num_steps": 128, "updates": 2, "feats": "rf,idf", "precision": cli.precision}
        tiny = {"num_envs": 8, "num_steps": 16, "updates": 1, "feats": "rf", "precision": "fp32"}
        bench = argparse.Namespace(**vars(args) | {"env_groups": groups} | (table if big else tiny))
        rows += throughput.measure_each(bench, groups=True)
    info = results.machine(device)

    settings = {"label": "Breakout", "num_envs": bench.num_envs, "num_steps": bench.num_steps, "epochs": bench.epochs,
                "minibatches": bench.minibatches, "threads": cores, "workers": cores, "env_groups": 1, "device": device,
                "tf32": False, "malloc": process.MALLOC}  # fmt: skip
    text = report(cli, device, check, settings, runs, rows, info)
    cli.out.parent.mkdir(parents=True, exist_ok=True)
    cli.out.write_text(text)
    print(text)
    if device == "cuda":
        command = "bash benchmarks/gpu_check.sh"
        results.record(settings, info, rows, [], "", command)
    print(f"results in {cli.out}")
    if not passed:
        sys.exit(1)


if __name__ == "__main__":
    main()
