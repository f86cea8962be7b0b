"""Everything a run carries from one update to the next, built fresh or restored from a checkpoint.

A checkpoint is exactly `TrainingState.state_dict()` plus the run's identity (run_key, run id), so
what is saved, what is restored and what a preempted run falls back to cannot drift apart. A run on
several ranks saves its weights once and, in `ranks`, what differs between them: each rank's random
streams and its envs' reward filter.
"""

from __future__ import annotations

import copy
import random
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch

from curiosity.algo.agent import Agent, RandomAgent
from curiosity.algo.ppo import make_optimizer
from curiosity.algo.reward import RewardNormalizer
from curiosity.config import Config, ConfigError, PolicyKind, Precision
from curiosity.envs import random_agent_obs_stats
from curiosity.run.episodes import EpisodeStats

CHECKPOINT_VERSION = 1


def rank_seed(seed: int, rank: int) -> int:
    """A rank's process seed: the reference's seed + 1000 * rank (its run.py, get_experiment_environment)."""
    return seed + 1000 * rank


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


class Learner(NamedTuple):
    """What PPO updates (curiosity.algo.ppo.learn's first three arguments)."""

    agent: Agent
    optimizer: torch.optim.Optimizer
    reward_norm: RewardNormalizer


@dataclass
class TrainingState:
    agent: Agent | RandomAgent
    optimizer: torch.optim.Optimizer | None  # None for the random agent, which learns nothing
    reward_norm: RewardNormalizer | None
    rng: np.random.Generator
    episodes: EpisodeStats = field(default_factory=EpisodeStats)
    update: int = 0  # updates completed
    curve: list[dict] = field(default_factory=list)  # one row of metrics per completed update
    elapsed_s: float = 0.0  # training time, summed over every attempt of the run
    ranks: list[dict] | None = None  # on rank 0 of several: each rank's rank_part() as of the last update

    @property
    def learning(self) -> bool:
        return self.learner() is not None

    def learner(self) -> Learner | None:
        """What PPO updates: the agent, its optimiser and the reward normaliser; None for the random agent."""
        if not isinstance(self.agent, Agent) or self.optimizer is None or self.reward_norm is None:
            return None
        return Learner(self.agent, self.optimizer, self.reward_norm)

    def rank_part(self) -> dict:
        """What only this rank knows: its random streams and its envs' reward filter."""
        rewems = None if self.reward_norm is None or self.reward_norm.filter.rewems is None else (
            self.reward_norm.filter.rewems.cpu())  # fmt: skip
        return {"rng": rng_state(self.rng), "rewems": rewems}

    def state_dict(self) -> dict:
        state = {
            "version": CHECKPOINT_VERSION,
            "update": self.update,
            "elapsed_s": self.elapsed_s,
            "episodes": self.episodes.state_dict(),
            "rng": rng_state(self.rng),
            "curve": self.curve,
        }
        learner = self.learner()
        if learner is not None:
            state |= {
                "agent": learner.agent.state_dict(),
                "optimizer": learner.optimizer.state_dict(),
                "reward_norm": learner.reward_norm.state_dict(),
            }
        if self.ranks is not None:
            state |= {"world_size": len(self.ranks), "ranks": self.ranks}
        return state

    def snapshot(self) -> dict:
        """A copy of state_dict() that later updates do not touch: what a run interrupted mid-update saves."""
        return copy.deepcopy(self.state_dict())

    def load_state_dict(self, state: dict, device: torch.device, rank: int = 0) -> None:
        """Restore a checkpoint of the same world size (curiosity/run/trainer.py checks it), as rank `rank`."""
        own = state["ranks"][rank] if "ranks" in state else {"rng": state["rng"], "rewems": None}
        learner = self.learner()
        if learner is not None:
            learner.agent.load_state_dict(state["agent"])
            learner.optimizer.load_state_dict(state["optimizer"])
            reward_norm = (
                state["reward_norm"] if "ranks" not in state else {**state["reward_norm"], "rewems": own["rewems"]}
            )
            learner.reward_norm.load_state_dict(reward_norm, device)
        self.episodes.load_state_dict(state["episodes"])
        restore_rng(own["rng"], self.rng)
        self.ranks = state.get("ranks")
        self.update, self.elapsed_s, self.curve = state["update"], state["elapsed_s"], list(state["curve"])


def obs_stats(cfg: Config) -> tuple[np.ndarray, float]:
    """The random agent's observation mean and std (docs/authors-code.md §4), refused if they cannot normalise."""
    ob_mean, ob_std = random_agent_obs_stats(cfg.env, cfg.scale.obs_norm_steps, cfg.seed)
    if not (np.isfinite(ob_std) and ob_std > 0):
        raise ConfigError(
            f"the random agent's observations over scale.obs_norm_steps={cfg.scale.obs_norm_steps} steps have "
            f"std {ob_std}: normalised observations would be infinite; raise scale.obs_norm_steps"
        )
    return ob_mean, ob_std


def build_state(
    cfg: Config, obs_shape: tuple, heads: tuple[int, ...], device: torch.device,
    stats: tuple[np.ndarray, float] | None, init: tuple[dict, str] | None = None, rank: int = 0,
) -> TrainingState:  # fmt: skip
    """A fresh state for `cfg` as rank `rank`: seeded RNGs, networks (from `init`'s weights, if given),
    optimiser, normalisers.

    `stats` are the observation statistics (`obs_stats`); None where a checkpoint or `init`'s weights
    bring their own.
    """
    rng = seed_everything(rank_seed(cfg.seed, rank))
    if cfg.agent.policy != PolicyKind.ppo:
        return TrainingState(RandomAgent(heads), None, None, rng)
    ob_mean, ob_std = stats if stats is not None else (np.zeros(obs_shape, np.float32), 1.0)
    agent = Agent(obs_shape, heads, cfg.feat, ob_mean, ob_std, cfg.precision == Precision.bf16).to(device)
    if init is not None:
        try:
            agent.load_state_dict(init[0])
        except RuntimeError as err:
            raise ConfigError(f"init_from={cfg.init_from!r}: its networks do not fit this run's ({err})") from None
    return TrainingState(agent, make_optimizer(agent, cfg.agent.lr), RewardNormalizer(cfg.agent.gamma), rng)
