"""Which runs of a study count, and one true line for each that does not: missing cells of a sweep's
grid, failed, stale or still-training runs, mixed settings, broken curves, duplicates."""

from __future__ import annotations

import itertools
import json
import socket
import time

import pandas as pd
from mlflow.entities import Run

from curiosity.process import alive
from curiosity.schema import EXT_RETURN_MEAN, OVERRIDES_TAG, SWEEPER_PARAMS_TAG, VOLATILE_KEYS

# Group options on the command line map to these params (each option file sets them to its own name).
GROUP_PARAMS = {"feat": "feat.kind", "agent": "agent.name", "scale": "scale.name"}


def count_once(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Finished runs of one (env, method, seed, setting) count once, never as extra seeds: the earliest is kept
    (of two that started at the same moment, the one that ended first, and the line says so).

    Called once the broken runs are gone (`drop_broken_runs`), so a short or NaN copy never displaces a
    complete one. The same run_key twice is one experiment recorded twice (pooled studies, a copied
    store); different run_keys for the same settings are a conflict (e.g. runs made by different code
    versions), reported.
    """
    finished = runs[runs.status == "FINISHED"]
    dropped, issues = [], []
    for (env, method, seed, _), group in finished.groupby(["env", "method", "seed", "setting"]):
        if len(group) < 2:
            continue
        group = group.sort_values(["start_time", "end_time", "run_id"])
        kept, rest = group.iloc[0], group.iloc[1:]
        dropped += list(rest.index)
        others = ", ".join(rest.run_id)
        tie = " (started at the same moment as another: the one that ended first)" * bool(
            (rest.start_time == kept.start_time).any()
        )
        if (rest.run_key == kept.run_key).all():
            issues.append(f"counted once: {env}/{method} seed {seed} has {len(group)} finished runs of run_key "
                          f"{kept.run_key}; kept {kept.run_id}{tie}, left out {others}")  # fmt: skip
        else:
            keys = ", ".join(sorted(set(group.run_key)))
            issues.append(f"conflict: {env}/{method} seed {seed} has {len(group)} finished runs of one setting "
                          f"but different run_keys ({keys}); kept the earliest, {kept.run_id}{tie}; "
                          f"left out {others}")  # fmt: skip
    return runs.drop(index=dropped), issues


def expected_cells(parent: Run) -> list[dict[str, str]]:
    """The grid a sweep's parent run describes: every combination of its swept values, as param values.

    Sweeper params (env sets, sweep files) come first and the command line replaces them, as in
    Hydra. Group options map to the param they set (feat=idf -> feat.kind=idf); the env group itself
    (env=atari48) and launch-only keys are not part of a cell.
    """
    sources = list(json.loads(parent.data.tags.get(SWEEPER_PARAMS_TAG, "{}")).items())
    sources += [o.split("=", 1) for o in parent.data.tags.get(OVERRIDES_TAG, "").split() if "=" in o]
    axes: dict[str, list[str]] = {}
    for key, value in sources:
        key = key.lstrip("+~")
        if key == "env" or key.startswith("hydra") or key.split(".")[0] in VOLATILE_KEYS:
            continue
        axes[GROUP_PARAMS.get(key, key)] = [v.strip() for v in str(value).split(",")]
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]


def _comparable(value: str | None):
    """A value as a cell compares it: numbers as floats, text case-folded; None for no value."""
    if value is None or value != value:  # a run without the param (None, or NaN in a frame) fills no cell
        return None
    value = str(value)
    try:
        number = float(value)
    except ValueError:
        return value.lower()
    return number if number == number else value.lower()  # NaN is not equal to itself; "nan" is


def _same(param: str | None, value: str) -> bool:
    """The same value: as text, case-folded, or as numbers (1 and 1.0); a missing param is no value."""
    mine = _comparable(param)
    return mine is not None and mine == _comparable(value)


def matches(row: dict, cell: dict[str, str]) -> bool:
    """Does the run (a run_row) fill this cell of a sweep's grid (param -> value)?"""
    # A random agent ignores feat (its run_key leaves it out), so any feat cell matches it.
    random = row.get("config.agent.name") == "random"
    return all(_same(row.get(f"config.{k}"), v) for k, v in cell.items() if not (random and k.startswith("feat.")))


def _sweeps_of(row: dict) -> tuple[str, ...]:
    """The parent runs a run counts for: its own, and each sweep that found it already finished."""
    return (row["parent_run_id"], *row["shared_with"].split())


ANY = object()  # the feat of a random agent's run: it fills every feat's cell


def _filled(row: dict, keys: list[str]):
    random = row.get("config.agent.name") == "random"
    return tuple(ANY if random and k.startswith("feat.") else _comparable(row.get(f"config.{k}")) for k in keys)


def _fillers(cell: dict[str, str], keys: list[str]) -> set[tuple]:
    """The `_filled` values of the runs that fill `cell` (as `matches` decides): its own, a random agent's."""
    return {tuple(_comparable(cell[k]) for k in keys),
            tuple(ANY if k.startswith("feat.") else _comparable(cell[k]) for k in keys)}  # fmt: skip


def runs_of_cells(rows: list[dict], cells: list[dict[str, str]]) -> list[list[dict]]:
    """Each cell's runs, in the rows' order, as `matches` finds them, by lookup: a sweep of the paper's
    size has some 1 000 cells and as many runs, a million `matches` calls one by one."""
    keys = list(cells[0]) if cells else []
    by_filled: dict[tuple, list[int]] = {}
    for i, row in enumerate(rows):
        by_filled.setdefault(_filled(row, keys), []).append(i)
    return [[rows[i] for i in sorted({i for f in _fillers(c, keys) for i in by_filled.get(f, [])})] for c in cells]


def missing_cells(runs: pd.DataFrame, parents: list[Run]) -> list[str]:
    """The cells of each sweep's grid that no run of it fills (`matches`, by lookup: a grid of the
    paper's size is some 600 cells of as many runs)."""
    issues = []
    rows = runs.to_dict("records")
    for parent in parents:
        mine = parent.info.run_id
        sweep = rows if len(parents) == 1 else [r for r in rows if mine in _sweeps_of(r)]
        cells = expected_cells(parent)
        keys = list(cells[0]) if cells else []
        filled = {_filled(r, keys) for r in sweep}
        missing = [cell for cell in cells if not _fillers(cell, keys) & filled]
        for cell in missing:
            issues.append("missing cell (no run): " + " ".join(f"{k}={v}" for k, v in cell.items()))
    return issues


def stale(row, now: float | None = None) -> str | None:
    """Why an unfinished run is probably dead, or None while it may still be training.

    Its lease says who trains it (curiosity/run/lease.py): a holder on this host whose process is
    gone is dead; elsewhere, a lease not renewed by its heartbeat (every lease_seconds / 4, on a server)
    past its expiry is. A run without a lease tag is taken at its word.
    """
    host, _, rest = row.lease.partition(":")
    if host == socket.gethostname() and rest.partition(":")[0].isdigit():
        pid = int(rest.partition(":")[0])
        return None if alive(pid) else f"its trainer, pid {pid} on this host, is gone"
    if row.lease and row.lease_expires < (now or time.time()):
        return f"lease expired {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(row.lease_expires))}"
    return None


def unfinished(runs: pd.DataFrame) -> list[str]:
    """The runs left out for not having finished: stale (probably dead), still running, failed or killed."""
    issues = []
    for row in runs[runs.status != "FINISHED"].itertuples():
        dead = stale(row) if row.status == "RUNNING" else None
        if dead is not None:
            issues.append(f"stale ({dead}): probably dead; re-launch the sweep to resume it; left out: "
                          f"{row.run_name} ({row.run_id})")  # fmt: skip
            continue
        what = {"RUNNING": "still running", "FAILED": "failed", "KILLED": "killed"}.get(row.status, row.status)
        reason = f": {row.error}" if row.error else ""
        issues.append(f"{what}, left out: {row.run_name} ({row.run_id}){reason}")
    return issues


def mixed_settings(runs: pd.DataFrame) -> list[str]:
    """The cells whose finished runs differ in a setting: kept apart (separate_settings), never averaged."""
    finished = runs[runs.status == "FINISHED"]
    return [f"{env}/{method}: runs with different settings ({', '.join(_differing_config(group))}) are kept apart"
            for (env, method), group in finished.groupby(["env", "method"]) if group.setting.nunique() > 1]  # fmt: skip


def unequal_budgets(runs: pd.DataFrame) -> list[str]:
    """The games whose methods were trained for different budgets: compared at the shortest (tables.EQUAL_FRAMES)."""
    issues = []
    for env, group in runs[runs.status == "FINISHED"].groupby("env"):
        budgets = group.groupby("method").total_steps.first()
        if budgets.nunique() > 1:
            frames = int(budgets.min()) * int(group.frame_skip.iloc[0])
            issues.append(
                f"{env}: budgets differ between methods ({', '.join(f'{m}: {b}' for m, b in budgets.items())} agent "
                f"steps): every comparison takes each method at the shortest, {frames:,} frames"
            )
    return issues


def _differing_config(group: pd.DataFrame) -> list[str]:
    cols = [c for c in group if c.startswith("config.") and c != "config.seed" and c.split(".")[1] not in VOLATILE_KEYS]
    return [c[len("config.") :] for c in cols if group[c].nunique(dropna=False) > 1]


def separate_settings(runs: pd.DataFrame) -> pd.DataFrame:
    """Never average runs whose settings differ: label each run of a method by the config values that
    differ between its runs of one env, e.g. 'rf (scale.num_envs=128)' and 'rf (scale.num_envs=2048)';
    on every env alike, so one setting has one name (and one line style) throughout."""
    runs = runs.copy()
    for method, group in runs.groupby("method"):
        keys = sorted({k for _, one_env in group.groupby("env") if one_env.setting.nunique() > 1
                       for k in _differing_config(one_env)})  # fmt: skip
        for i, row in group.iterrows() if keys else ():
            values = ", ".join(f"{k}={row['config.' + k]}" for k in keys)
            runs.loc[i, "method"] = f"{method} ({values})"
    return runs


def silent_runs(runs: pd.DataFrame, curves: pd.DataFrame) -> list[str]:
    """The finished runs kept in the study that never finished an episode (no finite return anywhere)."""
    finished = runs[runs.status == "FINISHED"]
    heard = set(curves[curves.metric == EXT_RETURN_MEAN].run_id)
    silent = finished[~finished.run_id.isin(heard)]
    if silent.empty:
        return []
    names = ", ".join(sorted(silent.run_name))
    return [f"no episode finished, so no extrinsic return, in {len(silent)} run(s): {names}"]


def drop_broken_runs(runs: pd.DataFrame, curves: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """FINISHED runs whose curve cannot stand beside the others leave the study, each listed: a curve of
    one point (no line, no band), one that ends before the run's budget (it would cut every
    comparison's common frame grid short), or a return that ends in NaN (its final value is unknown)."""
    finite = curves.dropna(subset=["value"])
    last, points = finite.groupby("run_id").step.max(), finite.groupby("run_id").step.nunique()
    returns = curves[curves.metric == EXT_RETURN_MEAN].sort_values("step")
    tail = returns.groupby("run_id").value.agg(lambda v: bool(v.notna().any() and pd.isna(v.iloc[-1])))
    dropped, issues = [], []
    for row in runs[runs.status == "FINISHED"].itertuples():
        end, n = last.get(row.run_id), int(points.get(row.run_id, 0))
        if tail.get(row.run_id, False):
            issues.append(f"{EXT_RETURN_MEAN} ends in NaN, left out: {row.run_name} ({row.run_id})")
        elif n <= 1:
            issues.append(f"curve of {n} point{'s' * (n != 1)}, left out: {row.run_name} ({row.run_id})")
        elif row.total_steps and end < row.total_steps:
            issues.append(f"short run, left out: {row.run_name} ({row.run_id}) ends at step {int(end)} "
                          f"of its budget {row.total_steps}")  # fmt: skip
        else:
            continue
        dropped.append(row.Index)
    return runs.drop(index=dropped), issues
