"""Fine-tuning: the weights a run starts from when `init_from` names another run or a checkpoint file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from mlflow import MlflowClient

from curiosity.config import INIT_FROM, Config, ConfigError
from curiosity.run.checkpoints import load_checkpoint
from curiosity.run.errors import CheckpointError
from curiosity.run.store import RunState, find_run, sqlite_path
from curiosity.schema import run_key


def _load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def initial_weights(cfg: Config, uri: str) -> tuple[dict, str]:
    """The agent weights `init_from` names (see Config.init_from) and where they came from.

    Called before this run exists in the store, so a missing source run creates nothing.
    """
    value = cfg.init_from
    assert value is not None, "initial_weights is only called with init_from set"
    if value.endswith(".pt"):
        return _load(Path(value))["agent"], str(Path(value).resolve())
    db = sqlite_path(uri)
    if db is not None and not db.exists():  # MlflowClient would create (and migrate) the file first
        raise ConfigError(f"init_from={value!r}: no such run: the store {uri} does not exist yet")
    client = MlflowClient(uri)
    match = INIT_FROM.match(value)
    assert match is not None, "validate() checked init_from against INIT_FROM"
    if match.group("key"):
        key = match.group("key")
        field_type = type(getattr(cfg.env, key))
        sibling = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **{key: field_type(match.group("value"))}),
                                      init_from=None)  # fmt: skip
        exp = client.get_experiment_by_name(cfg.tracking.experiment)
        state, run = find_run(client, exp.experiment_id, run_key(sibling)) if exp else (RunState.NEW, None)
        if state != RunState.FINISHED:
            raise ConfigError(
                f"init_from={value!r}: the run to start from (run_key {run_key(sibling)}, env.{key}="
                f"{match.group('value')}) is {'not finished' if run else 'not in this experiment'}; train it first"
            )
        assert run is not None  # a finished state comes with its run
        run_id = run.info.run_id
    else:
        run_id = value
        try:
            client.get_run(run_id)
        except Exception:
            raise ConfigError(f"init_from={value!r}: no such run in the store {uri}") from None
    try:
        state = load_checkpoint(client, uri, run_id, _load)
    except CheckpointError as err:
        raise ConfigError(f"init_from={value!r}: {err}") from None
    if state is None:
        raise ConfigError(f"init_from={value!r}: run {run_id} has no checkpoint")
    return state["agent"], run_id
