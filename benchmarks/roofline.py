"""The most of env-only stepping training could keep on this machine: FLOPs per agent step against its rates.

    python benchmarks/roofline.py                          # rf and idf, fp32, Breakout, 128 envs x 128 steps
    python benchmarks/roofline.py --feats rf --precision fp32,bf16
    python benchmarks/roofline.py --quick                  # tiny settings, seconds: what the test runs

For each feat, the floating-point operations of one agent step's share of an update, as the trainer
runs them, counted by torch.utils.flop_counter (convolutions and matrix products, forward and backward;
elementwise work is not counted) on a real rollout of a few envs at the same rollout length:
  policy        the rollout's policy passes (forward, no grad)
  reward        the reward pass: features of x_t and x_{t+1} and the dynamics model's prediction
  optimisation  update_epochs x forward and backward of the policy, the dynamics model, and the
                features where they train (random features are computed once, in the reward pass)
Then this machine's rates, measured here: a matrix product shaped like the policy's dense layer (fp32,
or bf16 under autocast) and env-only stepping at the paper's env count (random actions). If every
counted FLOP ran at that rate, training would run at
    bound SPS = 1 / (1 / env-only SPS + FLOP per step / rate)
and keep at most `bound of env-only` = bound SPS / env-only SPS of the emulator's speed. A target above
it cannot be met by making the same arithmetic faster, only by doing less of it or on faster units
(bf16 on matrix units, a GPU). Prints a table; appends nothing (benchmarks/RESULTS.md cites it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from curiosity import process  # noqa: E402

process.configure()  # before torch, as run.py does

COUNT_ENVS = 8  # envs of the rollout whose FLOPs are counted: per agent step, the env count does not matter


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--feats", default="rf,idf")
    parser.add_argument("--precision", default="fp32")
    parser.add_argument("--num-envs", type=int, default=128, help="envs stepped for the env-only rate")
    parser.add_argument("--num-steps", type=int, default=128)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--backend", default="auto", help="Atari's env.backend for the env-only rate")
    parser.add_argument("--quick", action="store_true", help="tiny settings, seconds: checks the harness")
    return parser.parse_args()


def flops_per_step(feat: str, precision: str, num_steps: int, epochs: int) -> dict[str, float]:
    """Counted FLOPs per agent step of each part of one update, on a rollout of COUNT_ENVS Breakout envs."""
    import numpy as np
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from curiosity.algo.agent import Agent
    from curiosity.algo.ppo import learn, make_optimizer
    from curiosity.algo.reward import RewardNormalizer, intrinsic_reward
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import make_vec_env
    from curiosity.envs.atari import AtariConfig

    cfg = AgentConfig(update_epochs=epochs, num_minibatches=COUNT_ENVS)
    with make_vec_env(AtariConfig(game="Breakout"), list(range(COUNT_ENVS)), 0) as venv:
        torch.manual_seed(0)
        shape = venv.observation_shape
        agent = Agent(shape, venv.action_heads, FeatConfig(kind=feat), np.zeros(shape, np.float32), 50.0,
                      bf16=precision == "bf16")  # fmt: skip
        with FlopCounterMode(display=False) as policy:
            rollout = RolloutCollector(venv, num_steps, torch.device("cpu")).collect(agent)
    with FlopCounterMode(display=False) as reward:
        intrinsic_reward(agent, rollout)
    optimizer = make_optimizer(agent, cfg.lr)
    with FlopCounterMode(display=False) as whole:  # reward pass + epochs, as the trainer calls it
        learn(agent, optimizer, RewardNormalizer(cfg.gamma), rollout, cfg, np.random.default_rng(0))
    steps = COUNT_ENVS * num_steps
    counted = {"policy": policy.get_total_flops(), "reward": reward.get_total_flops()}
    counted["optimisation"] = whole.get_total_flops() - counted["reward"]
    return {part: value / steps for part, value in counted.items()}


def matmul_rate(precision: str, rows: int = 2048, repeats: int = 20) -> float:
    """FLOP/s of a (rows x 3136) @ (3136 x 512) product: the shape of the policy's dense layer."""
    import torch

    a, b = torch.randn(rows, 3136), torch.randn(3136, 512)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
        for _ in range(3):
            a @ b
        start = time.perf_counter()
        for _ in range(repeats):
            a @ b
    return 2 * rows * 3136 * 512 * repeats / (time.perf_counter() - start)


def env_only_sps(num_envs: int, num_steps: int, workers: int, backend: str) -> float:
    """Agent steps per second of Breakout envs stepped alone with random actions, as the throughput benchmark
    (which times them after its rollouts: here one untimed rollout's worth of steps first)."""
    import numpy as np

    from curiosity.envs import make_vec_env
    from curiosity.envs.atari import AtariConfig

    actions = np.random.default_rng(1)
    with make_vec_env(AtariConfig(game="Breakout", backend=backend), list(range(num_envs)), workers) as venv:
        venv.reset()
        for _ in range(2):  # the second pass is the one timed
            start = time.perf_counter()
            for _ in range(num_steps):
                venv.step(actions.integers(0, venv.num_actions, num_envs))
        return num_envs * num_steps / (time.perf_counter() - start)


def main() -> None:
    args = parse_args()
    if args.quick:
        args.num_envs, args.num_steps, args.epochs, args.feats = 8, 16, 1, "rf"
    import torch

    torch.set_num_threads(args.threads)
    env_sps = env_only_sps(args.num_envs, args.num_steps, args.threads, args.backend)
    print(f"Breakout, {args.num_envs} envs x {args.num_steps} steps, {args.epochs} epochs, {args.threads} threads; "
          f"env-only {env_sps:.0f} agent steps/s (env.backend={args.backend})\n")  # fmt: skip
    print("| feat | precision | policy MFLOP | reward MFLOP | optimisation MFLOP | per step MFLOP "
          "| matmul GFLOP/s | compute-bound SPS | bound SPS | bound of env-only |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for precision in args.precision.split(","):
        rate = matmul_rate(precision)
        for feat in args.feats.split(","):
            parts = flops_per_step(feat, precision, args.num_steps, args.epochs)
            total = sum(parts.values())
            compute_sps = rate / total
            bound = 1 / (1 / env_sps + 1 / compute_sps)
            cells = " | ".join(f"{parts[k] / 1e6:.1f}" for k in ("policy", "reward", "optimisation"))
            print(f"| {feat} | {precision} | {cells} | {total / 1e6:.1f} | {rate / 1e9:.0f} | {compute_sps:.0f} "
                  f"| {bound:.0f} | {bound / env_sps:.2f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
