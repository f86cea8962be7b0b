"""A sweep's dry run in seconds: every job's config as Hydra's launcher would compose it, without launching.

Hydra's own path composes each job's config twice (its sweeper checks every job, then the launcher
composes it again), a fifth of a second each: minutes for the paper's grids. Composition differs
between jobs only through their group choices (feat=rf, env=atari48, +paper_env=Ant); the value
overrides (env.game=Pong, seed=1) are applied last, to the composed config, in order. So this path
asks Hydra's loader once per distinct set of group choices and applies each job's value overrides
with Hydra's own function, which is what the loader does last in every composition
(ConfigLoaderImpl._load_configuration_impl). The jobs and their override lists come from Hydra's
BasicSweeper, and the store is read once for every run_key.

Anything this path does not cover (another sweeper, --cfg or --help, a job that does not compose or
validate, a store that does not answer) goes to Hydra's own path, which says what is wrong as a launch
would. The lines printed are the ones Hydra's path prints, less Hydra's own log lines; nothing is
created, not even the sweep's folder (tests/study/test_preview.py compares the two).
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

from hydra._internal.callbacks import Callbacks
from hydra._internal.config_loader_impl import ConfigLoaderImpl
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra._internal.defaults_list import Overrides
from hydra._internal.hydra import Hydra
from hydra._internal.utils import create_automatic_config_search_path, get_args_parser
from hydra.core.config_search_path import SearchPathQuery
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from curiosity.config import Config
from curiosity.process import available_cores
from curiosity.run.store import lookup_states
from curiosity.schema import run_key, tracking_uri
from curiosity.study.cores import share_machine
from curiosity.study.sweep import dry_run_line, summary
from curiosity.study.validation import validate

BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


def preview(argv: list[str], main_file: Path, config_path: str, config_name: str) -> bool:
    """Print the dry run of the sweep this command line launches; False where Hydra's path must run it.

    `main_file`, `config_path` and `config_name` are what run.py gives `hydra.main`."""
    args = get_args_parser().parse_args(argv)
    if args.help or args.hydra_help or args.cfg or args.info or args.shell_completion or args.run:
        return False
    if args.experimental_rerun or any(o.lstrip("+~").startswith("hydra.searchpath") for o in args.overrides):
        return False
    # The search path hydra._internal.utils._run_hydra builds.
    search_path = create_automatic_config_search_path(str(main_file), None, args.config_path or config_path)
    if args.config_dir is not None:
        if not Path(args.config_dir).is_dir():
            return False
        search_path.prepend("command-line", f"file://{Path(args.config_dir).resolve()}",
                            SearchPathQuery(provider="schema"))  # fmt: skip
    hydra = Hydra.create_main_hydra2(task_name=main_file.stem, config_search_path=search_path)
    try:
        return _preview(hydra, args, args.config_name or config_name)
    finally:
        GlobalHydra.instance().clear()


def _preview(hydra: Hydra, args, config_name: str) -> bool:
    overrides = list(args.overrides)
    try:
        master = hydra.compose_config(config_name, overrides, run_mode=RunMode.MULTIRUN, with_log_configuration=False)
        # A run or a multirun, as hydra._internal.utils._run_app decides from the mode this config sets.
        if master.hydra.mode != RunMode.MULTIRUN:
            if not args.multirun:
                return False  # a single run's dry run: one composition either way
            overrides.append("hydra.mode=MULTIRUN")
            master = hydra.compose_config(config_name, overrides, run_mode=RunMode.MULTIRUN,
                                          with_log_configuration=False)  # fmt: skip
    except Exception:
        return False  # Hydra's path says why, in its own words
    if not master.get("dry_run") or master.hydra.sweeper._target_ != BASIC_SWEEPER:
        return False
    Callbacks(master).on_multirun_start(config=master, config_name=config_name)  # a bad launcher setting exits 2
    try:
        typed = _compose_jobs(hydra, master, _jobs(hydra, master))
        keys = [run_key(cfg) for cfg in typed]
        stores: dict[tuple[str, str], list[str]] = {}  # (uri, experiment): its jobs' run_keys
        for cfg, key in zip(typed, keys, strict=True):
            stores.setdefault((tracking_uri(cfg.tracking), cfg.tracking.experiment), []).append(key)
        states = {
            key: state for (uri, exp), mine in stores.items() for key, state in lookup_states(uri, exp, mine).items()
        }
        lines, outcomes = [], []
        for job, (cfg, key) in enumerate(zip(typed, keys, strict=True)):
            line, cost = dry_run_line(cfg, states[key])
            lines.append(line)
            outcomes.append({"job": job, "status": states[key], "run_key": key, "cost": cost.to_dict()})
    except Exception:
        return False  # a job that does not compose or validate, a store that does not answer: as a launch says
    sys.stdout.write("".join(line + "\n" for line in [*lines, *summary(outcomes)]))
    sys.stdout.flush()
    return True


def _jobs(hydra: Hydra, master: DictConfig) -> list[list[str]]:
    """Each job's overrides, in order, as Hydra's BasicSweeper lists them (its sweep(), before it launches)."""
    sweeper = master.hydra.sweeper
    params = [f"{key}={value}" for key, value in (sweeper.get("params") or {}).items()]  # its _parse_config()
    task = OmegaConf.to_container(master.hydra.overrides.task, resolve=False)
    assert isinstance(task, list)
    parser = OverridesParser.create(config_loader=hydra.config_loader)
    batches = BasicSweeper.split_arguments(parser.parse_overrides([*params, *task]), sweeper.get("max_batch_size"))
    return [job for batch in batches for job in batch]


def _compose_jobs(hydra: Hydra, master: DictConfig, jobs: list[list[str]]) -> list[Config]:
    """Each job's typed config, as its launched job has it: composed, validated, given its CPU share."""
    loader = hydra.config_loader
    assert isinstance(loader, ConfigLoaderImpl)
    hydra_overrides = list(master.hydra.overrides.hydra)
    parser = OverridesParser.create(config_loader=loader)
    composed: dict[tuple[str, ...], tuple[Any, DictConfig]] = {}  # (HydraConfig's view, the task's config)
    typed = []
    parsed_once: dict[str, Override] = {}  # an override parses the same in every job: parse each once
    for job in jobs:  # what ConfigLoaderImpl.load_sweep_config composes for it
        lines = [*hydra_overrides, *job]
        for line in lines:
            if line not in parsed_once:
                [parsed_once[line]] = parser.parse_overrides([line])
        parsed = [parsed_once[line] for line in lines]
        values = Overrides(loader.repository, parsed).config_overrides
        choices = [line for line, o in zip(lines, parsed, strict=True) if all(o is not v for v in values)]
        # The group choices and the values of Hydra's own settings make the job's `hydra` node: composed once.
        own = (*choices, *(v.input_line or "" for v in values if v.is_hydra_override()))
        if own not in composed:
            cfg = loader.load_configuration(master.hydra.job.config_name, choices, RunMode.RUN)
            ConfigLoaderImpl._apply_overrides_to_config([v for v in values if v.is_hydra_override()], cfg)
            OmegaConf.copy_cache(from_config=master, to_config=cfg)
            task = copy.deepcopy(cfg)  # what Hydra's run_job hands the task function: all but `hydra`
            with read_write(task), open_dict(task):
                del task["hydra"]
            HydraConfig.instance().set_config(cfg)  # as the launcher sets it for the job (a copy of `hydra`)
            composed[own] = HydraConfig.instance().cfg, task
        HydraConfig.instance().cfg, task = composed[own]
        task = copy.deepcopy(task)  # and the job's values, applied last and in order, as the loader does
        ConfigLoaderImpl._apply_overrides_to_config([v for v in values if not v.is_hydra_override()], task)
        typed.append(share_machine(validate(task), available_cores()))
    return typed
