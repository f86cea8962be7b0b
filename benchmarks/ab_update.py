"""Each fast-path step of the update, off and on, timed in turn in one process: drift cancels out.

    python benchmarks/ab_update.py                       # rf and idf, fp32 and bf16, Breakout, 128 envs x 128 steps
    python benchmarks/ab_update.py --feats rf --precision bf16 --repeats 3
    python benchmarks/ab_update.py --feats rf --precision fp32 --compile   # + the networks torch.compile'd

This shared machine's speed drifts by a third within minutes, which swamps a 10 % step when a
before and an after run one after the other. Here every variant learns from the same rollout,
variants alternate (ABCABC...), and the table gives each variant's median seconds of `learn`
(reward pass and optimisation epochs, as the trainer runs them) and its speed-up over the first.
The variants switch one step at a time:
  before        the default per-tensor Adam; observations normalised in float32 (autocast rounds them)
  fused Adam    one fused Adam kernel over every parameter (curiosity.algo.ppo.make_optimizer)
  bf16 obs      also observations normalised straight into bf16 (Agent.normalise; bf16 only)
  compile       with --compile only: also the policy, features and dynamics torch.compile'd (inductor:
                convolutions and matrix products stay oneDNN's; the elementwise work between them fused).
                Measured on CPU and not kept (docs/measurements.md): the trainer has no such option
The last variant without --compile is the code as it runs. The warm-up column is each
variant's first `learn` (oneDNN primitives, the allocator, and compiling where compiled): a run pays it
once per process. Prints a table; appends nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from curiosity import process  # noqa: E402
from curiosity.schema import PERF_REWARD_S, PERF_UPDATE_S  # noqa: E402

process.configure()  # before torch, as run.py does


def variants(precision: str, compiled: bool) -> list[tuple[str, bool, bool, bool]]:
    """(name, fused Adam, bf16 observations, compiled)."""
    bf16 = precision == "bf16"
    steps = [("before", False, False, False), ("+ fused Adam", True, False, False)]
    steps += [("+ bf16 obs", True, True, False)] if bf16 else []
    return steps + ([("+ compile", True, bf16, True)] if compiled else [])


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--feats", default="rf,idf")
    parser.add_argument("--precision", default="fp32,bf16")
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--num-steps", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--compile", action="store_true", help="add a variant with the networks torch.compile'd")
    return parser.parse_args()


def learners(feat: str, precision: str, compiled: bool, obs_shape, heads: tuple[int, ...], mean, std, cfg) -> list:
    """One (name, agent, optimizer, reward normaliser, rng) per variant, all from the same seed."""
    import numpy as np
    import torch

    from curiosity.algo.agent import Agent
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.config import FeatConfig

    out = []
    for name, fused, bf16_obs, compile_ in variants(precision, compiled):
        torch.manual_seed(0)
        agent = Agent(obs_shape, heads, FeatConfig(kind=feat), mean, std, bf16=precision == "bf16")
        if not bf16_obs:  # the float32 path: autocast rounds the batch at each network's first conv
            agent.normalise = lambda obs, norm=agent.obs_norm: norm(obs)  # type: ignore[method-assign]
        if compile_:  # in place: the state dict and every caller stay as they are
            for net in (agent.policy, agent.features, agent.dynamics):
                net.compile()
        optimizer = torch.optim.Adam([p for p in agent.parameters() if p.requires_grad], lr=cfg.lr, fused=fused)
        out.append((name, agent, optimizer, RewardNormalizer(cfg.gamma), np.random.default_rng(0)))
    return out


def main() -> None:
    args = parse_args()
    import torch

    from curiosity.algo.agent import Agent
    from curiosity.algo.ppo import learn
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import make_vec_env, random_agent_obs_stats
    from curiosity.envs.atari import AtariConfig

    torch.set_num_threads(args.threads)
    env_cfg, cfg = AtariConfig(game="Breakout"), AgentConfig()
    with make_vec_env(env_cfg, list(range(args.num_envs)), args.threads) as venv:
        mean, std = random_agent_obs_stats(env_cfg, 500, 0)
        torch.manual_seed(0)
        collector_agent = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind="rf"), mean, std)
        rollout = RolloutCollector(venv, args.num_steps, torch.device("cpu")).collect(collector_agent)

    print(
        f"Breakout, {args.num_envs} envs x {args.num_steps} steps, {cfg.update_epochs} epochs x "
        f"{cfg.num_minibatches} minibatches, {args.threads} threads; median of {args.repeats}, variants in turn\n"
    )
    print("| feat | precision | variant | warm-up s | learn s | reward s | optimisation s | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    for feat in args.feats.split(","):
        for precision in args.precision.split(","):
            variants_ = learners(feat, precision, args.compile, venv.observation_shape, venv.action_heads, mean,
                                 std, cfg)  # fmt: skip
            warm_up = {}
            for name, agent, optimizer, norm, rng in variants_:  # allocator, oneDNN primitives, compiling
                start = time.perf_counter()
                learn(agent, optimizer, norm, rollout, cfg, rng)
                warm_up[name] = time.perf_counter() - start
            times: dict[str, list[tuple[float, float, float]]] = {name: [] for name, *_ in variants_}
            for _ in range(args.repeats):
                for name, agent, optimizer, norm, rng in variants_:
                    start = time.perf_counter()
                    metrics = learn(agent, optimizer, norm, rollout, cfg, rng)
                    times[name].append((time.perf_counter() - start, metrics[PERF_REWARD_S], metrics[PERF_UPDATE_S]))
            base = statistics.median(t[0] for t in times["before"])
            for name, measured in times.items():
                total, reward, update = (statistics.median(t[i] for t in measured) for i in range(3))
                cells = f"{warm_up[name]:.1f} | {total:.2f} | {reward:.2f} | {update:.2f} | {base / total:.2f}x"
                print(f"| {feat} | {precision} | {name} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
