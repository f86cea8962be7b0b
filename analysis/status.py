"""python -m analysis <sweep> --status: where a sweep stands while it runs, from the store alone.

Each cell of the sweep's grid (from its parent run's recorded overrides) is finished, training (its
run's lease is held by a live trainer), stopped (checkpointed after a signal, an outage or its
launcher's end: resumable), stale (its trainer is gone or its lease ran out), failed (the run's
error), or not started. Stopped and stale cells resume when the sweep is launched again. The time
left is the agent steps still to train, at the training jobs' own measured rate.
"""

from __future__ import annotations

import math

import pandas as pd
from mlflow import MlflowClient

from analysis.checks import expected_cells, runs_of_cells, stale
from analysis.load import resolve_target, run_row
from curiosity.schema import ALWAYS_LOGGED

STATES = ("finished", "training", "stopped", "stale", "failed", "not started")
RESUME = "re-launch the sweep to resume it"


def cell_states(client: MlflowClient, target: str) -> tuple[str, pd.DataFrame]:
    """(the sweep's name, one row per cell: its name, state, why, step, budget and agent steps/s)."""
    runs, name, parent = resolve_target(client, target)
    if parent is None:
        raise SystemExit(f"{target!r} is an experiment, not a sweep: --status takes a sweep name or parent run id")
    rows = [run_row(r) for r in runs]
    cells = expected_cells(parent)
    varying = [k for k in (cells[0] if cells else {}) if len({c[k] for c in cells}) > 1] or list(
        cells[0] if cells else {}
    )
    table = []
    for cell, mine in zip(cells, runs_of_cells(rows, cells), strict=True):
        table.append({"cell": " ".join(f"{k}={cell[k]}" for k in varying), **_state(client, mine)})
    return name, pd.DataFrame(table, columns=["cell", "state", "why", "step", "budget", "sps"])


def _state(client: MlflowClient, runs: list[dict]) -> dict:
    by_status = {s: [r for r in runs if r["status"] == s] for s in ("FINISHED", "RUNNING", "FAILED", "KILLED")}
    if by_status["FINISHED"]:
        return {"state": "finished", "why": "", "step": None, "budget": None, "sps": None}
    for run in by_status["RUNNING"]:
        dead = stale(pd.Series(run))
        if dead is None:
            history = client.get_metric_history(run["run_id"], ALWAYS_LOGGED)
            step = max((m.step for m in history), default=0)
            sps = history[-1].value if history else math.nan
            return {"state": "training", "why": run["run_name"], "step": step, "budget": run["total_steps"], "sps": sps}
    if by_status["RUNNING"]:
        run = by_status["RUNNING"][0]
        why = f"{run['run_name']}: {stale(pd.Series(run))}; {RESUME}"
        return {"state": "stale", "why": why, "step": None, "budget": run["total_steps"], "sps": None}
    ended = by_status["FAILED"] + by_status["KILLED"]
    if ended:
        run = max(ended, key=lambda r: r["start_time"])
        if run["stop_reason"] and not run["error"]:  # checkpointed on the way out
            why = f"{run['run_name']}: {run['stop_reason']}; {RESUME}"
            return {"state": "stopped", "why": why, "step": None, "budget": run["total_steps"], "sps": None}
        return {"state": "failed", "why": f"{run['run_name']}: {run['error'] or run['status'].lower()}",
                "step": None, "budget": run["total_steps"], "sps": None}  # fmt: skip
    return {"state": "not started", "why": "", "step": None, "budget": None, "sps": None}


def report(name: str, cells: pd.DataFrame) -> list[str]:
    """One line per state with its count, the time left, then the cells that need action and those training."""
    counts = cells.state.value_counts()
    lines = [f"{name}: {len(cells)} cells"] + [f"  {state:<12} {counts.get(state, 0)}" for state in STATES]
    training = cells[cells.state == "training"]
    budget = pd.concat([training.budget, cells.budget]).dropna().max() if cells.budget.notna().any() else math.nan
    if len(training) and training.sps.sum() > 0 and budget == budget:
        left = float((training.budget - training.step).sum()) + budget * int(counts.get("not started", 0))
        rate = float(training.sps.sum())
        jobs = f"{len(training)} job{'s' * (len(training) != 1)}"
        lines.append(f"about {_duration(left / rate)} left at the training jobs' measured {rate:,.0f} agent steps/s "
                     f"({jobs}; stopped, stale and failed cells not counted)")  # fmt: skip
    action = cells[cells.state.isin(["stopped", "stale", "failed"])]
    if len(action):
        lines += ["needs action:"] + [f"  {c.state}: {c.cell}: {c.why}" for c in action.itertuples()]
    if len(training):
        lines += ["training:"] + [f"  {c.cell}: {c.why}, {_progress(c)}" for c in training.itertuples()]
    return lines


def _progress(cell) -> str:
    if not cell.sps == cell.sps:  # no update logged yet
        return f"starting (budget {int(cell.budget):,} agent steps)"
    return f"step {int(cell.step):,} of {int(cell.budget):,}, {cell.sps:,.0f} agent steps/s"


def _duration(seconds: float) -> str:
    minutes = max(1, round(seconds / 60))
    return f"{minutes // 60} h {minutes % 60} min" if minutes >= 60 else f"{minutes} min"
