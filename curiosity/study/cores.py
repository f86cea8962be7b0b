"""How many cores a job may use, resolved once: torch threads and env workers of each job.

Parallel jobs of a sweep split the machine (joblib runs n_jobs at once; SLURM and Ray allocate per
job), so `threads=0` and `env_workers=-1` become the job's share rather than every core.
"""

from __future__ import annotations

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from curiosity.config import Config, ConfigError


def is_multirun() -> bool:
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def cpu_share(launcher: DictConfig, cores: int) -> int:
    """How many of this machine's cores one job of the sweep may use, given how the launcher runs jobs."""
    target = str(launcher.get("_target_", ""))
    if "joblib" in target:  # n_jobs at once; -1 is every core, -2 all but one, ...
        n = int(launcher.get("n_jobs", -1))
        if n == 0 or cores + 1 + n < 1:
            raise ConfigError(f"hydra.launcher.n_jobs={n}; valid: a positive count, or -1 (every core) to -{cores}")
        return max(1, cores // max(1, cores + 1 + n if n < 0 else n))
    if "ray" in target.lower():  # Ray schedules by the task's num_cpus (1 unless set)
        return max(1, int(OmegaConf.select(launcher, "ray.remote.num_cpus") or 1))
    if "submitit" in target:  # SLURM gives each job its allocation; submitit_local runs every job at once
        return max(1, int(launcher.get("cpus_per_task") or 1)) if "Local" in target else cores
    return cores  # the basic launcher runs one job at a time


def share_machine(cfg: Config, cores: int) -> Config:
    """Resolve threads=0 and env_workers=-1 so parallel jobs split the cores instead of oversubscribing."""
    share = cpu_share(HydraConfig.get().launcher, cores) if is_multirun() else cores
    if cfg.threads == 0:
        cfg.threads = share
    if cfg.env_workers < 0:
        cfg.env_workers = min(cfg.scale.num_envs, share)
    return cfg
