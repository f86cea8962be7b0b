"""A gameplay video of the trained agent: the paper's results were judged by watching agents too."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import torch

from curiosity.algo.agent import Agent
from curiosity.config import EnvConfig
from curiosity.envs import env_fn

ATARI_HZ = 60
EMULATED = ("atari", "mario", "pong2p")  # consoles at 60 Hz; other families play at their env's render_fps


@torch.no_grad()
def record_video(agent: Agent, cfg: EnvConfig, path: Path, max_steps: int, seed: int, device) -> dict:
    """One episode (or `max_steps` agent steps) of the stochastic policy, as trained, rendered to mp4."""
    env = env_fn(cfg, render_mode="rgb_array")()
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    total, steps = 0.0, 0
    for steps in range(1, max_steps + 1):  # noqa: B007 (the count is returned)
        with agent.autocast():
            logits, _ = agent.policy(agent.normalise(torch.from_numpy(obs[None]).to(device)))
        obs, reward, terminated, truncated, _ = env.step(int(agent.heads.sample(logits.float())[0]))
        total += float(reward)
        frames.append(env.render())
        if terminated or truncated:
            break
    hz = ATARI_HZ if cfg.kind in EMULATED else env.metadata.get("render_fps") or 30
    env.close()
    fps = hz / cfg.frame_skip
    # Double the size (nearest) so the small Atari screen is watchable; dims stay even for H.264.
    frames = [np.repeat(np.repeat(f, 2, axis=0), 2, axis=1) for f in frames]
    imageio.mimwrite(path, frames, fps=fps, codec="libx264", macro_block_size=1, quality=7)
    return {"steps": steps, "return": total}
