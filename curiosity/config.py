"""Typed schema of the Hydra config, and the checks that run before any training.

Hydra merges every YAML option in `conf/` into these dataclasses, so a wrong type or an unknown key
in a file or on the command line fails while composing. Two holes remain, and `validate` closes them:
`+key=value` overrides bypass the schema, and some values are only wrong in combination
(`num_envs` not divisible by `num_minibatches`, an unknown Atari game).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf


# init_from: a run id, or env.<key>:<value> (the same config with that env value).
INIT_FROM = re.compile(r"^(?:[0-9a-f]{32}|env\.(?P<key>[a-z_]+):(?P<value>.+))$")


class ConfigError(ValueError):
    """A config value that cannot train: the message names the value and the valid choices."""


class Feat(Enum):
    rf = "rf"  # random features: a frozen, randomly initialised CNN
    idf = "idf"  # inverse-dynamics features
    vae = "vae"  # VAE posterior mean
    pixels = "pixels"  # normalised pixels, action-conditioned U-Net dynamics


class PolicyKind(Enum):
    ppo = "ppo"  # PPO on the mixed reward
    random = "random"  # uniform random actions: the baseline of the win-rate tables; nothing is trained


class Precision(Enum):
    fp32 = "fp32"
    bf16 = "bf16"  # bfloat16 autocast for the network passes; losses and rewards stay float32


@dataclass
class EnvConfig:
    """Base of every environment family; `kind` picks the factory in `curiosity.envs.FAMILIES`."""

    kind: str = MISSING


@dataclass
class AtariConfig(EnvConfig):
    """`*NoFrameskip-v4` semantics as in the authors' code (reference §5.1)."""

    kind: str = "atari"
    game: str = "Breakout"
    noop_max: int = 30
    frame_skip: int = 4
    max_episode_steps: int = 4500
    sticky_actions: float = 0.0  # repeat_action_probability; the reference uses none


@dataclass
class MarioConfig(EnvConfig):
    """Super Mario Bros on nes-py, with the reference's semantics (reference §5.2)."""

    kind: str = "mario"
    level: str = "1-1"  # <world>-<stage>: where each episode starts; play continues to the next levels
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (episodes end at game over)


@dataclass
class Pong2PConfig(EnvConfig):
    """Two-player Pong: one agent plays both paddles through the joint action (reference §5.3)."""

    kind: str = "pong2p"
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (an episode is a whole game)


@dataclass
class FeatConfig:
    kind: Feat = MISSING
    dim: int = 512
    layernorm: bool = False  # parameter-free layer norm of the features (reference --layernorm; rf/idf only)
    batchnorm: bool = False  # non-affine batch norm on the embedding (paper: Unity and Mario generalisation)
    spherical: bool = True  # vae only: one learned scalar pixel scale (reference 'vaesph')


@dataclass
class AgentConfig:
    """What PPO optimises. Defaults are the paper's (reference §7)."""

    name: str = "curiosity"
    policy: PolicyKind = PolicyKind.ppo
    ext_coeff: float = 0.0
    int_coeff: float = 1.0
    use_dones: bool = False  # False: 'death is not the end', GAE bootstraps through resets
    norm_rew: bool = True
    norm_adv: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 1e-4
    clip_coef: float = 0.1
    ent_coef: float = 0.001
    vf_coef: float = 1.0  # multiplies 0.5 * MSE, as the reference's total loss does
    update_epochs: int = 3
    num_minibatches: int = 8  # minibatches are whole env segments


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
    # Never put a password here: see the README's "Secrets" (MLflow's environment variables).
    uri: Optional[str] = None
    experiment: str = "curiosity"
    lease_seconds: float = 120.0  # a trainer that has not renewed its lease for this long counts as dead


@dataclass
class VideoConfig:
    enabled: bool = True
    max_steps: int = 1000  # agent steps; at 15 fps (60 Hz / frame skip 4) about a minute


@dataclass
class Config:
    env: Any = MISSING  # an EnvConfig subclass, chosen by the `env` group
    feat: FeatConfig = field(default_factory=FeatConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:<n>
    precision: Precision = Precision.fp32
    threads: int = 0  # torch threads; 0: every core this process may use
    env_workers: int = -1  # processes stepping the envs; -1: one per core (at most num_envs); 0: in-process
    env_lumps: int = 1  # groups of envs stepped in turn, so inference overlaps emulation (reference nlumps)
    # Start from another run's weights: a run id, a checkpoint file (.pt), or <env key>:<value>, the
    # finished run with this run's config but that env value (env.level:1-1: pre-trained on level 1-1).
    init_from: Optional[str] = None
    checkpoint_minutes: float = 5.0  # 0: after every update
    progress: bool = True  # progress bar on a terminal; one log line per update otherwise
    dry_run: bool = False  # print what each job would do (env, feat, seed, run_key, MLflow state) and exit


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    cs.store(group="schema/env", name="atari", node=AtariConfig)
    cs.store(group="schema/env", name="mario", node=MarioConfig)
    cs.store(group="schema/env", name="pong2p", node=Pong2PConfig)


register_configs()

def to_plain(cfg: Config) -> dict:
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


def _unknown_keys(node: DictConfig, prefix: str = "") -> list[tuple[str, list[str]]]:
    """Keys present in the composed config but absent from its dataclass (what `+key=` lets in)."""
    schema = OmegaConf.get_type(node)
    found = []
    if dataclasses.is_dataclass(schema):
        allowed = [f.name for f in dataclasses.fields(schema)]
        found += [(prefix + k, allowed) for k in node.keys() if k not in allowed]
    for key in node.keys():
        child = node._get_node(key)
        if isinstance(child, DictConfig) and not child._is_missing():
            found += _unknown_keys(child, f"{prefix}{key}.")
    return found


TRACKING_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "file", "databricks")
OBS_SHAPE = (4, 84, 84)  # every family's observation (curiosity/envs: the family contract)


def rollout_bytes(num_envs: int, num_steps: int, obs_shape: tuple[int, ...] = OBS_SHAPE) -> int:
    """Bytes of one rollout's buffers (curiosity/rollout.py: frames, episode starts, actions, log-probs,
    values, rewards, dones): each observation's newest frame once, plus x_0's stack."""
    k, h, w = obs_shape
    per_step = 8 + 8 + 4 + 4 + 4 + 1
    return num_envs * ((num_steps + k) * h * w + num_steps * per_step + 8 + 4)


def memory_lower_bound(scale: ScaleConfig, num_minibatches: int) -> int:
    """Bytes a run needs at least: the rollout, plus one minibatch's float32 observations and their copy."""
    k, h, w = OBS_SHAPE
    minibatch = scale.num_envs // max(1, num_minibatches) * (scale.num_steps + 1) * k * h * w * 4
    return rollout_bytes(scale.num_envs, scale.num_steps) + 2 * minibatch


def machine_memory() -> int:
    """Physical memory, or this process's cgroup limit where one is lower (containers, SLURM)."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    try:
        limit = open("/sys/fs/cgroup/memory.max").read().strip()
        if limit.isdigit():
            total = min(total, int(limit))
    except OSError:
        pass
    return total


def _check_numbers(typed: Config) -> None:
    """Values that can only crash or produce NaN, refused before anything exists in the store."""
    agent, scale = typed.agent, typed.scale
    for name in ("ext_coeff", "int_coeff", "gamma", "gae_lambda", "lr", "clip_coef", "ent_coef", "vf_coef"):
        if not math.isfinite(getattr(agent, name)):
            raise ConfigError(f"agent.{name}={getattr(agent, name)} must be a finite number")
    ranges = {"lr": (0, None), "clip_coef": (0, None), "gamma": (0, 1), "gae_lambda": (0, 1)}
    for name, (lo, hi) in ranges.items():
        value = getattr(agent, name)
        if value <= lo or (hi is not None and value > hi):
            raise ConfigError(f"agent.{name}={value} must be in ({lo}, {hi if hi is not None else 'inf'}]")
    for name in ("ent_coef", "vf_coef"):
        if getattr(agent, name) < 0:
            raise ConfigError(f"agent.{name}={getattr(agent, name)} must be >= 0")
    if typed.feat.dim < 1:
        raise ConfigError(f"feat.dim={typed.feat.dim} must be a positive integer (features of zero size are empty)")
    if agent.policy == PolicyKind.ppo and scale.obs_norm_steps < 1:
        raise ConfigError(f"scale.obs_norm_steps={scale.obs_norm_steps} must be >= 1: the observation std is estimated from them")
    if typed.seed < 0:
        raise ConfigError(f"seed={typed.seed} must be >= 0")
    if typed.threads < 0:
        raise ConfigError(f"threads={typed.threads}; valid: 0 (every core this job may use) or a positive count")
    if typed.env_workers < -1:
        raise ConfigError(f"env_workers={typed.env_workers}; valid: -1 (one per core), 0 (in-process) or a count")
    if typed.tracking.lease_seconds <= 0:
        raise ConfigError(f"tracking.lease_seconds={typed.tracking.lease_seconds} must be > 0")
    need, have = memory_lower_bound(scale, agent.num_minibatches), machine_memory()
    if need > have:
        raise ConfigError(
            f"scale.num_envs={scale.num_envs} x scale.num_steps={scale.num_steps} needs at least {need / 2**30:.1f} GiB "
            f"(rollout and one minibatch), more than this machine's {have / 2**30:.1f} GiB; use fewer envs or steps"
        )


def _check_environment(typed: Config) -> None:
    """Settings that name something outside the config: a device, a tracking store, a file."""
    if typed.device != "auto" and typed.device != "cpu" and not re.fullmatch(r"cuda(:\d+)?", typed.device):
        raise ConfigError(f"device={typed.device!r}; valid: auto, cpu, cuda, cuda:<index>")
    if typed.device.startswith("cuda"):
        import torch

        count = torch.cuda.device_count()
        index = int(typed.device.partition(":")[2] or 0)
        if index >= count:
            raise ConfigError(
                f"device={typed.device} but this machine has {count} CUDA device(s); valid: auto, cpu"
                + "".join(f", cuda:{i}" for i in range(count))
            )
    uri = os.environ.get("MLFLOW_TRACKING_URI") or typed.tracking.uri
    if uri:
        scheme = uri.split(":", 1)[0].split("+", 1)[0].lower() if "://" in uri or uri.startswith("file:") else ""
        if scheme not in TRACKING_SCHEMES:
            where = "$MLFLOW_TRACKING_URI" if os.environ.get("MLFLOW_TRACKING_URI") else "tracking.uri"
            raise ConfigError(
                f"{where} has an unknown scheme {scheme or '(none)'!r}; valid: "
                + ", ".join(f"{s}://" for s in TRACKING_SCHEMES)
            )
    if typed.init_from and typed.init_from.endswith(".pt") and not os.path.isfile(typed.init_from):
        raise ConfigError(f"init_from={typed.init_from!r}: no such checkpoint file")


def validate(cfg: DictConfig) -> Config:
    """Turn the composed config into typed objects, or raise ConfigError naming what is wrong."""
    unknown = _unknown_keys(cfg)
    if unknown:
        key, allowed = unknown[0]
        raise ConfigError(f"unknown config key '{key}'; valid keys there: {', '.join(allowed)}")
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"config values missing: {', '.join(missing)}")
    typed: Config = OmegaConf.to_object(cfg)
    if not isinstance(typed.env, EnvConfig):
        raise ConfigError("env must be chosen from the env group, e.g. env=atari")

    scale, agent = typed.scale, typed.agent
    for name in ("num_envs", "num_steps", "total_steps"):
        if getattr(scale, name) < 1:
            raise ConfigError(f"scale.{name}={getattr(scale, name)} must be a positive integer")
    if agent.num_minibatches < 1 or scale.num_envs % agent.num_minibatches:
        divisors = [d for d in range(1, scale.num_envs + 1) if scale.num_envs % d == 0]
        raise ConfigError(
            f"scale.num_envs={scale.num_envs} is not divisible by agent.num_minibatches={agent.num_minibatches}: "
            f"minibatches hold whole env segments. Valid agent.num_minibatches: {divisors}"
        )
    if scale.total_steps < scale.num_envs * scale.num_steps:
        raise ConfigError(
            f"scale.total_steps={scale.total_steps} is less than one update "
            f"(num_envs*num_steps = {scale.num_envs * scale.num_steps})"
        )
    if not 1 <= typed.env_lumps <= scale.num_envs:
        raise ConfigError(f"env_lumps={typed.env_lumps} must be between 1 and scale.num_envs={scale.num_envs}")
    if agent.update_epochs < 1:
        raise ConfigError(f"agent.update_epochs={agent.update_epochs} must be at least 1")
    if typed.feat.layernorm and typed.feat.kind in (Feat.vae, Feat.pixels):
        raise ConfigError(f"feat.layernorm=true works with feat=rf or feat=idf, not feat={typed.feat.kind.value}")
    if typed.init_from is not None:
        if typed.agent.policy != PolicyKind.ppo:
            raise ConfigError(f"init_from={typed.init_from!r} needs a learning agent, not agent={typed.agent.name}")
        match = INIT_FROM.match(typed.init_from)
        if not match and not typed.init_from.endswith(".pt"):
            raise ConfigError(
                f"init_from={typed.init_from!r}; valid: a run id (32 hex digits), a checkpoint file (*.pt), "
                "or <env key>:<value> (e.g. env.level:1-1, the finished run of this config on level 1-1)"
            )
        key = match.group("key") if match else None
        if key and key not in [f.name for f in dataclasses.fields(typed.env)]:
            raise ConfigError(f"init_from={typed.init_from!r}: env.{key} is not a key of env={typed.env.kind}")
    if typed.checkpoint_minutes < 0:
        raise ConfigError(f"checkpoint_minutes={typed.checkpoint_minutes} must be >= 0")
    _check_numbers(typed)
    _check_environment(typed)

    from curiosity.envs import validate_env

    validate_env(typed.env)
    return typed
