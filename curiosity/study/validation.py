"""The checks that run before anything trains: `validate` turns Hydra's composed config into the
typed `Config` of curiosity/config.py, or raises ConfigError naming the bad value and the valid
choices.

Hydra's structured schema already refuses a wrong type or an unknown key in a file. Left for here:
`+key=value` overrides (which bypass the schema), values only wrong in combination (`num_envs` not
divisible by `num_minibatches`), values that can only give NaN or crash, what names something
outside the config (a device, a store, a checkpoint file, a game), and a memory estimate.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

from omegaconf import DictConfig, OmegaConf

from curiosity.algo.features import kinds as feature_kinds
from curiosity.algo.features import space_class
from curiosity.config import INIT_FROM, Config, ConfigError, EnvConfig, PolicyKind, ScaleConfig
from curiosity.envs import validate_env
from curiosity.process import launched_ranks


def _unknown_keys(node: DictConfig, prefix: str = "") -> list[tuple[str, list[str]]]:
    """Keys present in the composed config but absent from its dataclass (what `+key=` lets in)."""
    schema = OmegaConf.get_type(node)
    found: list[tuple[str, list[str]]] = []
    if dataclasses.is_dataclass(schema):
        allowed = [f.name for f in dataclasses.fields(schema)]
        found += [(prefix + str(k), allowed) for k in node.keys() if k not in allowed]
    for key in node.keys():
        child = node._get_node(key)
        if isinstance(child, DictConfig) and not child._is_missing():
            found += _unknown_keys(child, f"{prefix}{key!s}.")
    return found


TRACKING_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "file", "databricks")
OBS_SHAPE = (4, 84, 84)  # every family's observation (curiosity/envs: the family contract)


def rollout_bytes(num_envs: int, num_steps: int, obs_shape: tuple[int, ...] = OBS_SHAPE) -> int:
    """Bytes of one rollout's buffers (curiosity/algo/rollout.py: frames, episode starts, actions, log-probs,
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


def _not_finite(node: object, prefix: str = "") -> list[str]:
    """Every float of the config, the env family's included, that is NaN or infinite (`key=value`)."""
    found = []
    for field in dataclasses.fields(node):  # type: ignore[arg-type]
        value = getattr(node, field.name)
        if dataclasses.is_dataclass(value):
            found += _not_finite(value, f"{prefix}{field.name}.")
        elif isinstance(value, float) and not math.isfinite(value):
            found.append(f"{prefix}{field.name}={value}")
    return found


def _check_numbers(typed: Config) -> None:
    """Values that can only crash or produce NaN, refused before anything exists in the store."""
    agent, scale = typed.agent, typed.scale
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
        raise ConfigError(
            f"scale.obs_norm_steps={scale.obs_norm_steps} must be >= 1: the observation std is estimated from them"
        )
    if typed.seed < 0:
        raise ConfigError(f"seed={typed.seed} must be >= 0")
    if typed.threads < 0:
        raise ConfigError(f"threads={typed.threads}; valid: 0 (every core this job may use) or a positive count")
    cores = os.cpu_count() or 1
    if not -1 <= typed.env_workers <= cores:  # a worker past the machine's cores only adds a process to wait on
        raise ConfigError(f"env_workers={typed.env_workers}; valid: -1 (one per core), 0 (in-process) or a count "
                          f"up to this machine's {cores} cores")  # fmt: skip
    if typed.video.enabled and typed.video.max_steps < 1:
        raise ConfigError(f"video.max_steps={typed.video.max_steps} must be >= 1 (or video.enabled=false)")
    if typed.tracking.lease_seconds <= 0:
        raise ConfigError(f"tracking.lease_seconds={typed.tracking.lease_seconds} must be > 0")
    if typed.tracking.outage_minutes < 0:
        raise ConfigError(f"tracking.outage_minutes={typed.tracking.outage_minutes} must be >= 0")
    need, have = memory_lower_bound(scale, agent.num_minibatches), machine_memory()
    if need > have:
        raise ConfigError(
            f"scale.num_envs={scale.num_envs} x scale.num_steps={scale.num_steps} needs at least "
            f"{need / 2**30:.1f} GiB "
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


def world_size(typed: Config) -> int:
    """The ranks `typed` trains on: distributed.procs, or what torchrun or srun started; not both."""
    procs, launched = typed.distributed.procs, launched_ranks()
    if procs < 1:
        raise ConfigError(f"distributed.procs={procs}; valid: 1 (one process) or more")
    if procs > 1 and launched > 1:
        raise ConfigError(f"distributed.procs={procs} in a process that is already one of {launched} ranks (torchrun "
                          "or srun): start the ranks one way, not both")  # fmt: skip
    return max(procs, launched)


def _check_ranks(typed: Config) -> None:
    """Each rank steps num_envs / ranks envs, cut into num_minibatches equal minibatches."""
    ranks, envs, minibatches = world_size(typed), typed.scale.num_envs, typed.agent.num_minibatches
    if typed.distributed.timeout_s <= 0:
        raise ConfigError(f"distributed.timeout_s={typed.distributed.timeout_s} must be > 0")
    if ranks == 1:
        return
    if envs % (ranks * minibatches):
        valid = [n for n in range(1, envs + 1) if envs % (n * minibatches) == 0]
        raise ConfigError(f"scale.num_envs={envs} does not divide among {ranks} ranks into agent.num_minibatches="
                          f"{minibatches} minibatches each; valid rank counts: {valid}")  # fmt: skip


def validate(cfg: DictConfig) -> Config:
    """Turn the composed config into typed objects, or raise ConfigError naming what is wrong."""
    unknown = _unknown_keys(cfg)
    if unknown:
        key, allowed = unknown[0]
        raise ConfigError(f"unknown config key '{key}'; valid keys there: {', '.join(allowed)}")
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"config values missing: {', '.join(missing)}")
    typed = OmegaConf.to_object(cfg)
    assert isinstance(typed, Config)  # the structured base_config schema
    if not isinstance(typed.env, EnvConfig):
        raise ConfigError("env must be chosen from the env group, e.g. env=atari")
    # No setting has a use for NaN or infinity (a budget, a time, a coefficient, a camera angle).
    if bad := _not_finite(typed):
        raise ConfigError(f"{bad[0]} must be a finite number")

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
    if not 1 <= typed.env_groups <= scale.num_envs:
        raise ConfigError(f"env_groups={typed.env_groups} must be between 1 and scale.num_envs={scale.num_envs}")
    if agent.update_epochs < 1:
        raise ConfigError(f"agent.update_epochs={agent.update_epochs} must be at least 1")
    if typed.feat.kind not in feature_kinds():
        raise ConfigError(f"unknown feat.kind={typed.feat.kind!r}; valid: {', '.join(feature_kinds())}")
    if typed.feat.layernorm and not space_class(typed.feat.kind).takes_layernorm:  # loads torch: only when asked
        takes = [kind for kind in feature_kinds() if space_class(kind).takes_layernorm]
        raise ConfigError(f"feat.layernorm=true works with feat={' or feat='.join(takes)}, not feat={typed.feat.kind}")
    if typed.init_from is not None:
        if typed.agent.policy != PolicyKind.ppo:
            raise ConfigError(f"init_from={typed.init_from!r} needs a learning agent, not agent={typed.agent.name}")
        match = INIT_FROM.match(typed.init_from)
        if not match and not typed.init_from.endswith(".pt"):
            raise ConfigError(
                f"init_from={typed.init_from!r}; valid: a run id (32 hex digits), a checkpoint file (*.pt), "
                "or <env key>:<value> (e.g. env.level:1-1, the finished run of this config on level 1-1)"
            )
        env_key = match.group("key") if match else None
        if env_key and env_key not in [f.name for f in dataclasses.fields(typed.env)]:
            raise ConfigError(f"init_from={typed.init_from!r}: env.{env_key} is not a key of env={typed.env.kind}")
    if typed.checkpoint_minutes < 0:
        raise ConfigError(f"checkpoint_minutes={typed.checkpoint_minutes} must be >= 0")
    _check_numbers(typed)
    _check_ranks(typed)
    _check_environment(typed)
    validate_env(typed.env)
    return typed
