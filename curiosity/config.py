"""Typed schema of the Hydra config: what every key is, its type and its default.

Hydra merges every YAML option in `conf/` into these dataclasses, so a wrong type or an unknown key
in a file or on the command line fails while composing. The checks that need more than a type (and
that know the environment families) are curiosity/study/validation.py's `validate`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from omegaconf import MISSING

# init_from: a run id, or env.<key>:<value> (the same config with that env value).
INIT_FROM = re.compile(r"^(?:[0-9a-f]{32}|env\.(?P<key>[a-z_]+):(?P<value>.+))$")


class ConfigError(ValueError):
    """A config value that cannot train: the message names the value and the valid choices."""


class PolicyKind(Enum):
    ppo = "ppo"  # PPO on the mixed reward
    random = "random"  # uniform random actions: the baseline of the win-rate tables; nothing is trained


class Precision(Enum):
    fp32 = "fp32"
    bf16 = "bf16"  # bfloat16 autocast for the network passes; losses and rewards stay float32


@dataclass
class EnvConfig:
    """Base of every environment family: each family's module (curiosity/envs/<family>.py) subclasses it
    with its own keys and a `kind` default of its name, and `curiosity.envs.families()` finds it there."""

    kind: str = MISSING
    frame_skip: int = 1  # agent steps repeat each action this many env frames (frames = steps * frame_skip)


@dataclass
class FeatConfig:
    kind: str = MISSING  # a module of curiosity/algo/features: rf, idf, vae, pixels
    dim: int = 512
    layernorm: bool = False  # parameter-free layer norm of the features (reference --layernorm; rf/idf only)
    batchnorm: bool = False  # non-affine batch norm on the embedding (paper: Unity and Mario generalisation)
    spherical: bool = True  # vae only: one learned scalar pixel scale (reference 'vaesph')


@dataclass
class AgentConfig:
    """What PPO optimises: PPO as the authors' code runs it, run.py's argparse defaults and the clip
    range cppo_agent.py hard-codes (docs/authors-code.md §7). The agent group (conf/agent/) sets only
    the reward mix and whether dones cut the return; the defaults are agent=curiosity."""

    name: str = "curiosity"
    policy: PolicyKind = PolicyKind.ppo
    ext_coeff: float = 0.0  # the game reward is never seen
    int_coeff: float = 1.0
    use_dones: bool = False  # False: 'death is not the end', GAE bootstraps through resets
    norm_rew: bool = True  # rewards divided by the running std of their discounted sum (no mean, no clip)
    norm_adv: bool = True  # advantages to mean 0, std 1, once per update over the whole batch
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 1e-4  # Adam, no gradient clipping
    clip_coef: float = 0.1
    ent_coef: float = 0.001
    vf_coef: float = 1.0  # multiplies 0.5 * MSE, as the reference's total loss does; no value clipping
    update_epochs: int = 3  # the paper's Figure 2 setting (its appendix: 6 for Mario scaling, 8 for the maze)
    num_minibatches: int = 8  # minibatches are whole env segments: 128 envs / 8 = 16 envs x 128 steps each


@dataclass
class ScaleConfig:
    """How much: the `scale` presets (paper, laptop, smoke) set these."""

    name: str = "paper"
    num_envs: int = 128
    num_steps: int = 128
    total_steps: int = 100_000_000  # agent steps (frames = steps * frame_skip)
    obs_norm_steps: int = 10_000  # random-agent steps for the observation mean and std


@dataclass
class TrackingConfig:
    # None: $MLFLOW_TRACKING_URI if set, else sqlite:///<cwd>/mlflow.db with artifacts in <cwd>/mlruns.
    # Never put a password here: see docs/operations.md, "Secrets" (MLflow's environment variables).
    uri: str | None = None
    experiment: str = "curiosity"
    # A trainer renews its lease on the run every lease_seconds / 4; one silent for lease_seconds counts
    # as dead, and a re-launched or requeued job takes the run over (docs/operations.md);
    # so a trainer that could not renew for lease_seconds (a server down that long) stops, its state in spool_dir.
    lease_seconds: float = 120.0
    # Past MLflow's own retries, an unreachable store does not stop training: metrics are buffered and
    # checkpoints go to spool_dir (a shared disk on a cluster) until it answers again, for at most
    # outage_minutes (on a server, at most lease_seconds); then the run stops with its state there, and
    # the same command resumes from it.
    outage_minutes: float = 30.0
    spool_dir: str = "~/.cache/curiosity/spool"


@dataclass
class VideoConfig:
    enabled: bool = True
    max_steps: int = 1000  # agent steps; at 15 fps (60 Hz / frame skip 4) about a minute


class RankLost(RuntimeError):
    """A collective failed: another rank of the run died, hung past distributed.timeout_s, or cannot be reached.

    Here, with the settings, because the trainer's collectives raise it and every layer's stops name it."""


@dataclass
class DistributedConfig:
    """One run on several processes (docs/distributed.md). Under torchrun or srun the launcher says how
    many; `procs` starts that many on this machine instead, from run.py's own command."""

    procs: int = 1
    # A collective that waits this long for another rank stops the run (a rank hung, or its machine gone;
    # a rank whose process died is noticed at once, by its closed sockets), resumable from its checkpoint.
    timeout_s: float = 300.0


@dataclass
class Config:
    env: Any = MISSING  # an EnvConfig subclass, chosen by the `env` group
    feat: FeatConfig = field(default_factory=FeatConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    distributed: DistributedConfig = field(default_factory=DistributedConfig)
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:<n>
    precision: Precision = Precision.fp32
    tf32: bool = False  # TF32 convolutions and matmuls on Ampere+ GPUs; off: true fp32, as the reference ran
    threads: int = 0  # torch threads; 0: every core this process may use
    # Processes stepping the envs (threads, on Atari's vector env); -1: one per core (at most num_envs);
    # 0: in-process
    env_workers: int = -1
    env_groups: int = 1  # groups of envs stepped in turn, so inference overlaps emulation (reference nlumps)
    # Start from another run's weights: a run id, a checkpoint file (.pt), or <env key>:<value>, the
    # finished run with this run's config but that env value (env.level:1-1: pre-trained on level 1-1).
    init_from: str | None = None
    checkpoint_minutes: float = 5.0  # 0: after every update
    progress: bool = True  # progress bar on a terminal; one log line per update otherwise
    dry_run: bool = False  # print what each job would do (env, feat, seed, run_key, MLflow state) and exit


def to_plain(cfg: Any) -> dict:
    """The config as JSON-ready dicts (enums as their values)."""

    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, Enum):
            return value.value
        return value

    return plain(cfg)


def flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out
