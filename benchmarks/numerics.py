"""What throughput.py's table cannot show: one rollout's storage at the scaling experiment's 2048 envs
(`--storage`), and bf16 against fp32 on the same batch (`--numerics`)."""

from __future__ import annotations


def storage(num_envs: int = 2048, num_steps: int = 128) -> dict:
    """Allocate (and touch) one rollout's buffers at the Mario scaling experiment's 2048 envs."""
    import torch

    from curiosity.study.validation import rollout_bytes

    k, h, w = 4, 84, 84
    frames = torch.ones((num_envs, num_steps + k, h, w), dtype=torch.uint8)  # touched: the pages are real
    stored = rollout_bytes(num_envs, num_steps, (k, h, w))
    unique = num_envs * num_steps * h * w
    del frames
    return {"num_envs": num_envs, "num_steps": num_steps, "stored_gb": stored / 1e9, "unique_gb": unique / 1e9,
            "ratio": stored / unique, "full_stacks_gb": num_envs * num_steps * k * h * w / 1e9}  # fmt: skip


def numerics(env_cfg, feats: list[str], threads: int, num_envs: int = 16, num_steps: int = 64) -> dict:
    """bf16 against fp32 on the same rollout and weights: intrinsic rewards and the first minibatch's losses."""
    import numpy as np
    import torch

    from curiosity.algo.agent import Agent, RandomAgent
    from curiosity.algo.ppo import ppo_losses
    from curiosity.algo.reward import intrinsic_reward
    from curiosity.algo.rollout import RolloutCollector
    from curiosity.config import AgentConfig, FeatConfig
    from curiosity.envs import make_vec_env, random_agent_obs_stats

    torch.set_num_threads(threads)
    out = {}
    with make_vec_env(env_cfg, list(range(num_envs)), 0) as venv:
        rollout = RolloutCollector(venv, num_steps, torch.device("cpu")).collect(RandomAgent(venv.action_heads))
        mean, std = random_agent_obs_stats(env_cfg, 500, 0)
    for feat in feats:
        torch.manual_seed(0)
        agent = Agent(venv.observation_shape, venv.action_heads, FeatConfig(kind=feat), mean, std)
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
