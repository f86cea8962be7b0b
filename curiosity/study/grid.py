"""A sweep as a grid: its identity (which parent run it is), its description on the dashboard, and
whether every swept value composes, checked before anything is created."""

from __future__ import annotations

import hashlib
import json
import math

from omegaconf import DictConfig, OmegaConf

from curiosity.schema import VOLATILE_KEYS


def describe_sweep(config: DictConfig) -> str:
    """The parent run's description on the dashboard: the command, the grid and how many jobs it makes."""
    grid = {k: [v.strip() for v in str(vals).split(",")] for k, vals in sweeper_params(config).items()}
    for override in config.hydra.overrides.task:
        key, _, value = override.partition("=")
        if "," in value:
            grid[key] = [v.strip() for v in value.split(",")]
    jobs = math.prod(len(values) for values in grid.values())
    lines = [f"Sweep `{config.hydra.job.config_name}`: `python run.py -m {' '.join(config.hydra.overrides.task)}`", ""]
    lines += [f"- **{key}**: {', '.join(values)}" for key, values in grid.items()]
    lines += ["", f"{jobs} jobs. Its runs are this run's children (`tags.mlflow.parentRunId`)."]
    return "\n".join(lines)


def sweeper_params(config: DictConfig) -> dict:
    """The sweeper params set by configs (env=atari48, a sweep file), as plain strings."""
    params = config.hydra.sweeper.get("params")
    return {} if params is None else dict(OmegaConf.to_container(params, resolve=True))  # type: ignore[arg-type]


def sweep_key(config: DictConfig) -> str:
    """Identity of a sweep: its primary config, its sweeper params and its command-line overrides.

    Launch-only settings (launcher, dry_run, device, ...) are left out, so re-launching the same
    sweep on another launcher finds the same parent run.
    """
    volatile = (*VOLATILE_KEYS, "hydra")
    task = sorted(o for o in config.hydra.overrides.task if o.lstrip("+~").split("=")[0].split(".")[0] not in volatile)
    identity = {"config": config.hydra.job.config_name, "params": sweeper_params(config), "task": task}
    blob = json.dumps(identity, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def each_value_composes(config: DictConfig) -> bool:
    """Whether every value of every swept key composes: checked before the parent run (and a store) exist.

    Hydra's sweeper composes each job, but only after on_multirun_start, so a typo in one value
    (`feat=rf,nope`, `feat.dim=8,abc`) would leave a new store and an empty parent run behind. One
    composition per value, not per job: each value with the first of the others.
    """
    if "BasicSweeper" not in str(config.hydra.sweeper.get("_target_", "")):
        return True  # another sweeper's params have their own syntax (intervals, choices)
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser

    loader = GlobalHydra.instance().config_loader()
    parsed = OverridesParser.create(config_loader=loader).parse_overrides(
        [f"{k}={v}" for k, v in sweeper_params(config).items()] + list(config.hydra.overrides.task)
    )  # the order BasicSweeper.sweep uses: the config's params, then the command line (which wins)
    choices: dict[str, list[str]] = {}
    for override in parsed:
        key = override.get_key_element()
        if override.is_discrete_sweep():
            choices[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            choices[key] = [f"{key}={override.get_value_element_as_str()}"]
    first = {key: values[0] for key, values in choices.items()}
    jobs = [list(first.values())] + [
        list((first | {key: value}).values()) for key, values in choices.items() for value in values[1:]
    ]
    try:
        for overrides in jobs:
            loader.load_sweep_config(master_config=config, sweep_overrides=overrides)
    except Exception:  # Hydra's error, which its own check reports in its words
        return False
    return True
