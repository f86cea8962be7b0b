"""Studies written straight through MLflow's public client (not the project's tracking code), as
real sweeps leave them: runs recorded twice, filtered grids, odd names."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from markdown_it import MarkdownIt
from mlflow.entities import Metric, Param

STEPS = [100, 200, 300]


def sweep_parent(client, name="grid", params=None, overrides="feat=rf"):
    exp = client.get_experiment_by_name("curiosity") or client.get_experiment(client.create_experiment("curiosity"))
    tags = {"is_sweep": "true", "sweep": name, "overrides": overrides, "sweeper_params": json.dumps(params or {})}
    return client.create_run(exp.experiment_id, run_name=name, tags=tags)


def public_run(
    client,
    parent,
    env,
    seed,
    values,
    feat="rf",
    run_key=None,
    status="FINISHED",
    agent="curiosity",
    steps=STEPS,
    budget=300,
    config=None,
    metric="ext/return_mean",
):
    """One run as the trainer records it: identity tags, the flattened config, an ext/return_mean history."""
    tags = {"env": env, "feat": feat, "agent": agent, "seed": str(seed), "scale": "smoke",
            "run_key": run_key or f"{env}-{feat}-{seed}", "sweep": parent.data.tags["sweep"],
            "mlflow.parentRunId": parent.info.run_id}  # fmt: skip
    run = client.create_run(parent.info.experiment_id, run_name=f"{env}-{feat}-s{seed}", tags=tags)
    params = {"env.game": env, "feat.kind": feat, "agent.name": agent, "seed": seed, "scale.name": "smoke",
              "scale.total_steps": budget, "scale.num_envs": 1, "scale.num_steps": 100,
              "env.frame_skip": 4, **(config or {})}  # fmt: skip
    metrics = [Metric(k, v, 0, s) for s, v in zip(steps, values, strict=True) for k, v in {"perf/sps": 1.0,
               metric: v}.items()]  # fmt: skip
    client.log_batch(run.info.run_id, metrics=metrics, params=[Param(k, str(v)) for k, v in params.items()])
    client.set_terminated(run.info.run_id, status)
    return run.info.run_id


# Names that would break a table or turn into markup if written as they are.
ODD_GAMES = ["Pong|2", "A*B_c*", "<b>x</b>", "$5 [x](y)", "back\\slash", "`tick`", "~~gone~~", "a&amp;b"]


MARKDOWN = MarkdownIt("commonmark").enable("table")


def rendered_tables(text: str) -> list[list[list[str]]]:
    """Every table in `text` as a Markdown parser renders it: rows (header first) of cell texts. A cell
    that renders as anything but plain text (emphasis, a link, HTML, code) fails."""
    found, rows, row = [], [], None
    for token in MARKDOWN.parse(text):
        if token.type == "table_open":
            rows = []
        elif token.type == "tr_open":
            row = []
        elif token.type == "inline" and row is not None:
            markup = {child.type for child in token.children or []} - {"text", "text_special"}
            assert not markup, (token.content, markup)
            row.append("".join(child.content for child in token.children or []))
        elif token.type == "tr_close":
            rows.append(row)
            row = None
        elif token.type == "table_close":
            found.append(rows)
    return found


def odd_study(client, games):
    parent = sweep_parent(client, params={"env.game": ",".join(games)}, overrides="feat=rf,idf agent=curiosity,random")
    for i, game in enumerate(games):
        public_run(client, parent, game, 0, [1.0, 2.0, 3.0 + i], run_key=f"{i}-rf")
        public_run(client, parent, game, 0, [1.0, 2.0, 2.5 + i], feat="idf", run_key=f"{i}-idf")
        public_run(client, parent, game, 0, [2.0, 2.0, 2.0], agent="random", feat="none", run_key=f"{i}-random")
    return parent


def digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None
