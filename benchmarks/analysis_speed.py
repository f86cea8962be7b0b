"""How long `python -m analysis` takes on a study of the paper's size, cold and warm.

    python benchmarks/analysis_speed.py                      # 54 envs x rf, idf, pixels, random x 3 seeds
    python benchmarks/analysis_speed.py --envs 8 --points 50 # smaller, for a quick look
    python benchmarks/analysis_speed.py --profile            # also where the cold run's time goes
    python benchmarks/analysis_speed.py --sweeps 20          # and the same sweep among 19 others in one store

Writes a synthetic study (a sweep parent and one run per env x method x seed, each with its curve as
the trainer logs it: a `curves/curve.csv` artifact and the metric history) through MLflow's public
client into a new SQLite store, then times the CLI in a fresh process twice: cold (no curve cache,
so every curve is downloaded and parsed) and warm (the Parquet cache the first run left). Both write
every table and figure; PDFs only with --pdf, as the CLI. Target on 2 cores: <= 20 s cold, <= 10 s warm.

With --sweeps N, the store is copied and N - 1 more sweeps of the same size are added to the copy
(`speed-01`, ...: the first sweep's rows copied in SQL, each run under a new id, its sweep, parent
and run_key tags its own; the client would take a minute per sweep), and the same passes and
`--status` are timed on `speed` in both stores: a lab's store holds many studies, and analysing
one must not cost more for the others (target: within 1.5x of the sweep alone).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from curiosity import process  # noqa: E402
from curiosity.schema import (  # noqa: E402
    AGENT_TAG,
    ENV_TAG,
    EXT_LENGTH_MEAN,
    EXT_RETURN_BEST,
    EXT_RETURN_MEAN,
    FEAT_TAG,
    IS_SWEEP_TAG,
    OVERRIDES_TAG,
    PARENT_TAG,
    PERF_SPS,
    RUN_KEY_TAG,
    SCALE_TAG,
    SEED_TAG,
    SWEEP_TAG,
    SWEEPER_PARAMS_TAG,
)

process.configure()

from mlflow import MlflowClient  # noqa: E402
from mlflow.entities import Metric, Param  # noqa: E402

METRICS = (EXT_RETURN_MEAN, EXT_RETURN_BEST, EXT_LENGTH_MEAN)


def write_study(uri: str, envs: int, methods: list[str], seeds: int, points: int) -> None:
    """A finished sweep named `speed` in `uri`: curves that rise by method and game, with seed noise."""
    client = MlflowClient(uri)
    exp = client.create_experiment("curiosity")
    games = [f"Game{i:02d}" for i in range(envs)]
    feats = ",".join(m for m in methods if m != "random")
    agents = "curiosity,random" if "random" in methods else "curiosity"
    tags = {IS_SWEEP_TAG: "true", SWEEP_TAG: "speed", SWEEPER_PARAMS_TAG: json.dumps({"env.game": ",".join(games)}),
            OVERRIDES_TAG: f"feat={feats} agent={agents} seed={','.join(map(str, range(seeds)))}"}  # fmt: skip
    parent = client.create_run(exp, run_name="speed", tags=tags)
    rng = np.random.default_rng(0)
    steps = np.linspace(0, 1_000_000, points + 1)[1:].astype(int)
    with tempfile.TemporaryDirectory() as tmp:
        for g, game in enumerate(games):
            for m, method in enumerate(methods):
                for seed in range(seeds):
                    scale = (1 + g) * (0.2 if method == "random" else 1 + 0.3 * m)
                    values = scale * (steps / steps[-1] if method != "random" else 1) + rng.normal(
                        0, 0.05 * scale, points
                    )
                    one_run(client, parent, game, method, seed, steps, values, Path(tmp))
    client.set_terminated(parent.info.run_id)


def one_run(client, parent, game: str, method: str, seed: int, steps, values, tmp: Path) -> None:
    """One finished run as the trainer records it: identity tags, the config, the history and curve.csv."""
    agent, feat = ("random", "none") if method == "random" else ("curiosity", method)
    tags = {ENV_TAG: game, FEAT_TAG: feat, AGENT_TAG: agent, SEED_TAG: str(seed), SCALE_TAG: "paper",
            SWEEP_TAG: "speed", RUN_KEY_TAG: f"{game}-{method}-{seed}", PARENT_TAG: parent.info.run_id}  # fmt: skip
    run = client.create_run(parent.info.experiment_id, run_name=f"{game}-{method}-s{seed}", tags=tags)
    params = {"env.game": game, "feat.kind": feat, "agent.name": agent, "seed": seed, "scale.name": "paper",
              "scale.total_steps": int(steps[-1]), "scale.num_envs": 128, "scale.num_steps": 128,
              "env.frame_skip": 4, "agent.update_epochs": 3, "agent.num_minibatches": 8}  # fmt: skip
    rows = [{"update": u + 1, "step": int(step), "frames": int(step) * 4, "time_s": float(u), EXT_RETURN_MEAN: v,
             EXT_RETURN_BEST: 1.2 * v, EXT_LENGTH_MEAN: 500.0 + 10 * u, PERF_SPS: 1000.0}
            for u, (step, v) in enumerate(zip(steps, values, strict=True))]  # fmt: skip
    metrics = [Metric(k, float(r[k]), 0, r["step"]) for r in rows for k in (*METRICS, PERF_SPS)]
    for i in range(0, len(metrics), 1000):
        client.log_batch(run.info.run_id, metrics=metrics[i : i + 1000])
    client.log_batch(run.info.run_id, params=[Param(k, str(v)) for k, v in params.items()])
    with open(tmp / "curve.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    client.log_artifact(run.info.run_id, str(tmp / "curve.csv"), "curves")
    client.set_terminated(run.info.run_id)


RUN_TABLES = ("tags", "params", "metrics", "latest_metrics")  # every row of a run's, keyed by run_uuid


def copy_sweeps(db: Path, copies: int) -> None:
    """`copies` more sweeps like `speed` in the SQLite store `db`: sweep k's runs are speed's, each
    under a new id, with `speed-k` for its sweep tag, its own parent and `-k` after its run_key.
    Their artifact_uri is the original's: only `speed`'s curves are read."""
    con = sqlite3.connect(db)
    originals = [row[0] for row in con.execute("SELECT run_uuid FROM runs")]
    con.execute("CREATE TEMP TABLE copy (old TEXT PRIMARY KEY, new TEXT, k TEXT)")
    for k in range(1, copies + 1):
        con.execute("DELETE FROM copy")
        con.executemany("INSERT INTO copy VALUES (?, ?, ?)", [(old, uuid.uuid4().hex, f"{k:02d}") for old in originals])
        columns = [row[1] for row in con.execute("PRAGMA table_info(runs)")]
        chosen = ", ".join("copy.new" if c == "run_uuid" else f"runs.{c}" for c in columns)
        con.execute(f"INSERT INTO runs ({', '.join(columns)}) SELECT {chosen} FROM runs JOIN copy ON run_uuid = old")
        for table in RUN_TABLES:
            columns = [row[1] for row in con.execute(f"PRAGMA table_info({table})")]
            chosen = ", ".join(_copied(c, table) for c in columns)
            con.execute(f"INSERT INTO {table} ({', '.join(columns)}) SELECT {chosen} "
                        f"FROM {table} AS t JOIN copy ON t.run_uuid = copy.old")  # fmt: skip
    con.commit()
    con.close()


def _copied(column: str, table: str) -> str:
    if column == "run_uuid":
        return "copy.new"
    if table == "tags" and column == "value":
        parent = "(SELECT c.new FROM copy AS c WHERE c.old = t.value)"
        return (f"CASE t.key WHEN '{SWEEP_TAG}' THEN t.value || '-' || copy.k WHEN '{RUN_KEY_TAG}' THEN t.value "
                f"|| '-' || copy.k WHEN '{PARENT_TAG}' THEN {parent} ELSE t.value END")  # fmt: skip
    return f"t.{column}"


def timed(uri: str, out: Path, cache: Path, pdf: bool, profile: Path | None) -> float:
    command = [sys.executable, *(["-m", "cProfile", "-o", str(profile)] if profile else []), "-m", "analysis",
               "speed", "--out", str(out), "--cache", str(cache), "--no-log", "--tracking-uri", uri,
               *(["--pdf"] if pdf else [])]  # fmt: skip
    return _seconds(command, uri)


def timed_status(uri: str) -> float:
    return _seconds([sys.executable, "-m", "analysis", "speed", "--status", "--tracking-uri", uri], uri)


def _seconds(command: list[str], uri: str) -> float:
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True, env={**os.environ, "MLFLOW_TRACKING_URI": uri})
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=54)
    parser.add_argument("--methods", default="rf,idf,pixels,random")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--points", type=int, default=100, help="curve points per run (updates logged)")
    parser.add_argument("--pdf", action="store_true", help="also write the PDFs")
    parser.add_argument("--profile", action="store_true", help="print the cold run's 25 costliest functions")
    parser.add_argument("--dir", type=Path, help="keep the study here, and reuse it if it is there already")
    parser.add_argument("--sweeps", type=int, default=1, help="also time it among this many sweeps in one store")
    args = parser.parse_args()
    methods = args.methods.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.dir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        uri = f"sqlite:///{work / 'mlflow.db'}"
        start = time.perf_counter()
        if not (work / "mlflow.db").exists():
            write_study(uri, args.envs, methods, args.seeds, args.points)
        written = time.perf_counter() - start
        profile = work / "cold.prof" if args.profile else None
        alone = passes(uri, work, args.pdf, profile)
        runs = args.envs * len(methods) * args.seeds
        print(f"\nanalysis of {args.envs} envs x {len(methods)} methods x {args.seeds} seeds = {runs} runs, "
              f"{args.points} points each (written in {written:.0f} s); {platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} cores")  # fmt: skip
        print("| pass | seconds | target |\n|---|---|---|")
        print(f"| cold (no curve cache) | {alone['cold']:.1f} | <= 20 |\n| warm (cached curves) | {alone['warm']:.1f} "
              f"| <= 10 |\n| --status | {alone['status']:.1f} | |")  # fmt: skip
        if args.sweeps > 1:
            shutil.copyfile(work / "mlflow.db", work / "many.db")
            copy_sweeps(work / "many.db", args.sweeps - 1)
            among = passes(f"sqlite:///{work / 'many.db'}", work / "many", args.pdf, None)
            print(f"\nthe same sweep among {args.sweeps} in one store ({args.sweeps * (runs + 1)} runs)")
            print(f"| pass | alone | among {args.sweeps} | ratio | target |\n|---|---|---|---|---|")
            for name, key in (
                ("cold (no curve cache)", "cold"),
                ("warm (cached curves)", "warm"),
                ("--status", "status"),
            ):
                print(f"| {name} | {alone[key]:.1f} | {among[key]:.1f} | {among[key] / alone[key]:.2f} | <= 1.5 |")
        if profile:
            import pstats

            pstats.Stats(str(profile)).sort_stats("cumulative").print_stats(25)


def passes(uri: str, work: Path, pdf: bool, profile: Path | None) -> dict[str, float]:
    """Seconds of the analysis cold (no curve cache) and warm, and of --status, on sweep `speed` of `uri`."""
    work.mkdir(exist_ok=True)
    shutil.rmtree(work / "cache", ignore_errors=True)  # cold means cold
    cold = timed(uri, work / "cold", work / "cache", pdf, profile)
    return {"cold": cold, "warm": timed(uri, work / "warm", work / "cache", pdf, None), "status": timed_status(uri)}


if __name__ == "__main__":
    main()
