"""One training run, top to bottom: set-up or resume, then rollout -> reward -> update, logged to MLflow.

Read with run.py (entry point), rollout.py (collection), reward.py (intrinsic reward and
normalisation) and ppo.py (advantages and the update).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from curiosity.agent import Agent, RandomAgent
from curiosity.config import (
    INIT_FROM,
    AgentConfig,
    Config,
    ConfigError,
    PolicyKind,
    Precision,
    flatten,
    run_key,
    to_plain,
)
from curiosity.envs import env_fn, env_label, make_vec_env, random_agent_obs_stats
from curiosity.episodes import EpisodeStats
from curiosity.ppo import explained_variance, gae, normalize_advantages, ppo_update
from curiosity.reward import RewardNormalizer, intrinsic_reward, mix_rewards
from curiosity.rollout import Rollout, RolloutCollector
from curiosity.sweep import available_cores
from curiosity.tracking import Tracker, find_run, git_sha
from curiosity.video import record_video

log = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(f"device={name} but no CUDA device is available; use device=cpu or device=auto")
    return torch.device(name)


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def rng_state(rng: np.random.Generator) -> dict:
    state = {"python": random.getstate(), "torch": torch.get_rng_state(), "numpy": rng.bit_generator.state}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict, rng: np.random.Generator) -> None:
    random.setstate(state["python"])
    torch.set_rng_state(state["torch"])
    rng.bit_generator.state = state["numpy"]
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def env_seeds(seed: int, start_update: int, num_envs: int) -> list[int]:
    """Independent seeds per env; a resumed run gets new ones so it does not replay its first episodes."""
    return [int(s) for s in np.random.SeedSequence([seed, start_update]).generate_state(num_envs)]


def train(cfg: Config, parent_run_id: str | None = None) -> str:
    """Train one run to its budget (a child of `parent_run_id` if new). Returns 'finished' or 'already finished'."""
    key = run_key(cfg)
    label = env_label(cfg.env)
    learning = cfg.agent.policy == PolicyKind.ppo
    feat = cfg.feat.kind.value if learning else "none"
    tags = {
        "env": label,
        "env_family": cfg.env.kind,
        "feat": feat,
        "agent": cfg.agent.name,
        "scale": cfg.scale.name,
        "seed": str(cfg.seed),
        "git_sha": git_sha(),
    }
    name = f"{label}-{feat if learning else cfg.agent.name}-s{cfg.seed}"
    with Tracker(cfg.tracking, key, name, tags, parent_run_id) as tracker:
        log.info("MLflow store %s (run %s, run_key %s)", tracker.uri, tracker.run_id, key)
        log.info("dashboard: mlflow ui --backend-store-uri %s", tracker.uri)
        if tracker.state == "finished":
            log.info("run_key %s already finished (MLflow run %s); nothing to do", key, tracker.run_id)
            return "already finished"
        _train(cfg, tracker)
        tracker.finish()
    return "finished"


def _train(cfg: Config, tracker: Tracker) -> None:
    torch.set_num_threads(cfg.threads or available_cores())
    device = resolve_device(cfg.device)
    scale, agent_cfg = cfg.scale, cfg.agent
    learning = agent_cfg.policy == PolicyKind.ppo
    batch = scale.num_envs * scale.num_steps
    num_updates = math.ceil(scale.total_steps / batch)

    # -- set-up, or restore everything from the last checkpoint ----------------------------------
    rng = seed_everything(cfg.seed)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt_path = tracker.checkpoint_path(tmp) if tracker.state == "resumable" else None
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True) if ckpt_path else None
    start_update = ckpt["update"] if ckpt else 0
    workers = cfg.env_workers if cfg.env_workers >= 0 else min(scale.num_envs, available_cores())
    seeds = env_seeds(cfg.seed, start_update, scale.num_envs)
    lumps = [make_vec_env(cfg.env, [int(s) for s in part], workers) for part in np.array_split(seeds, cfg.env_lumps)]
    obs_shape, num_actions = lumps[0].observation_shape, lumps[0].num_actions
    try:
        optimizer = reward_norm = None
        if not learning:
            agent = RandomAgent(num_actions)
        else:
            if ckpt is None:
                ob_mean, ob_std = random_agent_obs_stats(env_fn(cfg.env), scale.obs_norm_steps, cfg.seed)
            else:
                ob_mean, ob_std = np.zeros(obs_shape, np.float32), 1.0  # the state dict has them
            bf16 = cfg.precision == Precision.bf16
            agent = Agent(obs_shape, num_actions, cfg.feat, ob_mean, ob_std, bf16).to(device)
            trainable = [p for p in agent.parameters() if p.requires_grad]
            optimizer = torch.optim.Adam(trainable, lr=agent_cfg.lr)  # TF defaults: betas (0.9, 0.999), eps 1e-8
            reward_norm = RewardNormalizer(agent_cfg.gamma)
        episodes = EpisodeStats()
        curve: list[dict] = []
        elapsed = 0.0
        if ckpt is None:
            tracker.log_params(flatten(to_plain(cfg)))
            _log_config(tracker, cfg)
            if cfg.init_from:
                state, source = initial_weights(cfg, tracker)
                try:
                    agent.load_state_dict(state)
                except RuntimeError as err:
                    raise ConfigError(f"init_from={cfg.init_from!r}: its networks do not fit this run's ({err})") from None
                tracker.set_tags({"init_from_run": source})
                log.info("initialised from %s (%s)", cfg.init_from, source)
        else:
            if learning:
                agent.load_state_dict(ckpt["agent"])
                optimizer.load_state_dict(ckpt["optimizer"])
                reward_norm.load_state_dict(ckpt["reward_norm"], device)
            episodes.load_state_dict(ckpt["episodes"])
            restore_rng(ckpt["rng"], rng)
            curve, elapsed = ckpt["curve"], ckpt["elapsed_s"]
            # Rows saved with the checkpoint but not yet in MLflow (killed between the two writes).
            last = tracker.last_logged_step()
            tracker.log_rows([row for row in curve if row["step"] > last])
            log.info("resumed from update %d (%d agent steps)", start_update, start_update * batch)
        del ckpt
        collector = RolloutCollector(lumps, scale.num_steps, device)
        frame_skip = getattr(cfg.env, "frame_skip", 1)
        flushed = curve[-1]["step"] if curve else -1
        last_save = time.monotonic()
        bar = tqdm(
            total=num_updates * batch,
            initial=start_update * batch,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            disable=not (cfg.progress and sys.stderr.isatty()),
        )

        def save(update: int) -> None:
            nonlocal flushed
            state = {
                "version": CHECKPOINT_VERSION,
                "run_key": tracker.run_key,
                "run_id": tracker.run_id,
                "update": update,
                "steps": update * batch,
                "elapsed_s": elapsed,
                "episodes": episodes.state_dict(),
                "rng": rng_state(rng),
                "curve": curve,
            }
            if learning:
                state |= {
                    "agent": agent.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "reward_norm": reward_norm.state_dict(),
                }
            tracker.save_checkpoint(lambda path: torch.save(state, path), update)
            tracker.log_rows([row for row in curve if row["step"] > flushed])
            flushed = curve[-1]["step"] if curve else flushed
            tracker.log_curve(curve)

        # -- the loop: rollout, then learn from it (reward -> update) ---------------------------
        for update in range(start_update + 1, num_updates + 1):
            start = time.perf_counter()
            rollout = collector.collect(agent)
            rollout_s = time.perf_counter() - start
            metrics = learn(agent, optimizer, reward_norm, rollout, agent_cfg, rng) if learning else {}
            seconds = time.perf_counter() - start
            elapsed += seconds
            steps = update * batch
            row = {
                "update": update,
                "step": steps,
                "frames": steps * frame_skip,
                "time_s": elapsed,
                **episodes.add(rollout.episodes),
                **metrics,
                "perf/sps": batch / seconds,
                "perf/rollout_s": rollout_s,
                "perf/env_s": rollout.env_seconds,
            }
            curve.append(row)
            _report(bar, row, batch)
            if update == num_updates or time.monotonic() - last_save >= cfg.checkpoint_minutes * 60:
                save(update)
                last_save = time.monotonic()
        bar.close()

        if cfg.video.enabled and learning:
            with tempfile.TemporaryDirectory() as tmp:
                info = record_video(agent, cfg.env, Path(tmp) / "agent.mp4", cfg.video.max_steps, cfg.seed, device)
                tracker.log_artifact(Path(tmp) / "agent.mp4", "video")
            log.info("gameplay video: %d steps, return %.1f (artifact video/agent.mp4)", info["steps"], info["return"])
    finally:
        for envs in lumps:
            envs.close()


def initial_weights(cfg: Config, tracker: Tracker) -> tuple[dict, str]:
    """The agent weights `init_from` names (see Config.init_from) and where they came from."""
    value = cfg.init_from
    if value.endswith(".pt"):
        if not Path(value).exists():
            raise ConfigError(f"init_from={value!r}: no such checkpoint file")
        return torch.load(value, map_location="cpu", weights_only=True)["agent"], str(Path(value).resolve())
    match = INIT_FROM.match(value)
    if match.group("key"):
        key = match.group("key")
        field_type = type(getattr(cfg.env, key))
        sibling = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **{key: field_type(match.group("value"))}),
                                      init_from=None)  # fmt: skip
        state, run = find_run(tracker.client, tracker.experiment_id, run_key(sibling))
        if state != "finished":
            raise ConfigError(
                f"init_from={value!r}: the run to start from (run_key {run_key(sibling)}, env.{key}="
                f"{match.group('value')}) is {'not finished' if run else 'not in this experiment'}; train it first"
            )
        run_id = run.info.run_id
    else:
        run_id = value
    with tempfile.TemporaryDirectory() as tmp:
        path = Tracker.checkpoint_of(tracker.client, tracker.uri, run_id, tmp)
        if path is None:
            raise ConfigError(f"init_from={value!r}: run {run_id} has no checkpoint")
        return torch.load(path, map_location="cpu", weights_only=True)["agent"], run_id


def learn(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    reward_norm: RewardNormalizer,
    rollout: Rollout,
    cfg: AgentConfig,
    rng: np.random.Generator,
) -> dict[str, float]:
    """Reward (with the pre-update networks), advantages, then the PPO epochs; returns this update's metrics."""
    start = time.perf_counter()
    intrinsic = intrinsic_reward(agent, rollout)
    rewards = mix_rewards(rollout.ext_rewards, intrinsic.rewards, cfg.ext_coeff, cfg.int_coeff)
    if cfg.norm_rew:
        rewards = reward_norm(rewards)
    advantages, returns = gae(
        rewards, rollout.values, rollout.last_values, rollout.dones, cfg.gamma, cfg.gae_lambda, cfg.use_dones
    )
    adv_mean = advantages.mean().item()
    if cfg.norm_adv:
        advantages = normalize_advantages(advantages)
    reward_s = time.perf_counter() - start

    losses = ppo_update(agent, optimizer, rollout, advantages, returns, intrinsic.features, cfg, rng)
    return {
        "int/reward_mean": intrinsic.rewards.mean().item(),
        "int/reward_std": intrinsic.rewards.std(unbiased=False).item(),
        "int/norm_std": reward_norm.rms.var**0.5,
        "feat/variance": intrinsic.feature_variance,
        **{f"loss/{k}": losses[k] for k in ("policy", "value", "entropy", "aux", "dynamics", "total")},
        "ppo/approx_kl": losses["approx_kl"],
        "ppo/clipfrac": losses["clipfrac"],
        "ppo/explained_variance": explained_variance(rollout.values, returns),
        "ppo/adv_mean": adv_mean,
        "ppo/return_mean": returns.mean().item(),
        "perf/reward_s": reward_s,
        "perf/update_s": time.perf_counter() - start - reward_s,
    }


def _log_config(tracker: Tracker, cfg: Config) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "config.yaml"
        path.write_text(OmegaConf.to_yaml(OmegaConf.create(to_plain(cfg))))
        tracker.log_artifact(path)


def _report(bar: tqdm, row: dict, batch: int) -> None:
    ret = row.get("ext/return_mean", float("nan"))
    int_rew = row.get("int/reward_mean", float("nan"))
    if bar.disable:
        log.info(
            "update %d  steps %d  sps %.0f  ext return %.2f  int reward %.4g",
            row["update"],
            row["step"],
            row["perf/sps"],
            ret,
            int_rew,
        )
    else:
        bar.set_postfix(sps=f"{row['perf/sps']:.0f}", ext_ret=f"{ret:.2f}", int_rew=f"{int_rew:.3g}")
        bar.update(batch)
