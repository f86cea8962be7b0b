"""python -m analysis <sweep name | parent run id | experiment> [more ...] --out <dir>

Regenerates every table and figure of a study, writes report.md beside them, and logs them to the
sweep's parent run (artifacts under analysis/) so they show in the MLflow dashboard.
"""

from __future__ import annotations

import argparse
import gc
import logging
from pathlib import Path

from mlflow.exceptions import MlflowException

from analysis.load import load_study
from analysis.report import build, log_to_parents
from analysis.status import cell_states, report
from analysis.store import open_store
from curiosity import process
from curiosity.process import redact
from curiosity.schema import ENV_TAG


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis", description=__doc__.splitlines()[0])
    parser.add_argument(
        "targets",
        nargs="+",
        help="sweep names (their parent runs' `sweep` tag), parent run ids or experiments; several are pooled",
    )
    parser.add_argument("--out", type=Path, help="folder for the tables, figures and report.md")
    parser.add_argument("--status", action="store_true", help="where each sweep stands, cell by cell; writes nothing")
    parser.add_argument(
        "--tracking-uri", default=None, help="default: $MLFLOW_TRACKING_URI, else sqlite:///<cwd>/mlflow.db"
    )
    parser.add_argument("--filter", default=None, help=f"an MLflow filter string, e.g. \"tags.{ENV_TAG} = 'Pong'\"")
    parser.add_argument("--cache", type=Path, default=Path(".cache/analysis"), help="Parquet cache of curves")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples for confidence intervals")
    parser.add_argument("--pdf", action="store_true", help="also write each figure as a PDF (for a paper)")
    parser.add_argument("--no-log", action="store_true", help="do not log the results to the sweep's parent run")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    process.configure()  # MLflow's environment and masked log records, as for training

    if args.out is None and not args.status:
        parser.error("--out is required (but for --status)")
    try:
        if args.status:
            return status(args.targets, args.tracking_uri)
        study = load_study(args.targets, args.tracking_uri, args.cache, args.filter)
    except MlflowException as err:  # the store refused (a file store MLflow 3 will not open, a bad --filter)
        raise SystemExit(f"MLflow: {redact(err.message.strip().splitlines()[0])}") from None
    if study.runs.empty:
        raise SystemExit(f"{study.name}: no runs in {study.uri}{' match --filter' if args.filter else ' yet'}")
    paths = build(study, args.out, reps=args.reps, pdf=args.pdf)
    print(f"{study.name}: {len(study.runs)} runs ({len(study.finished())} finished) from {study.uri}")
    for issue in paths["issues"]:
        print(f"  ! {issue}")
    for kind in ("tables", "figures", "report"):
        for path in paths[kind]:
            print(f"{kind[:-1] if kind != 'report' else 'report'}: {path}")
    if not args.no_log:
        logged = log_to_parents(study, args.out)
        for parent in logged:
            print(f"logged to parent run {parent} (artifacts: analysis/)")
        if not logged:
            print("not a sweep: nothing logged to MLflow (no parent run)")
    return 0


def status(targets: list[str], uri: str | None) -> int:
    client = open_store(uri)
    for target in targets:
        print("\n".join(report(*cell_states(client, target))))
    return 0


if __name__ == "__main__":
    # What MLflow, pandas and Matplotlib load lives as long as the process: out of
    # the collector's full passes while it runs, and out of those at its exit, when the interpreter
    # clears one module after another (docs/performance.md has what it saves).
    gc.freeze()
    code = main()
    gc.freeze()
    raise SystemExit(code)
