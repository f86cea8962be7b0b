"""Every table and figure of a study into one folder, a Markdown report page, and the sweep's parent run."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from mlflow import MlflowClient

from analysis import paper, render, tables
from analysis.figures import FIGURES
from analysis.load import Study

log = logging.getLogger(__name__)

SPARSE_LABELS = {"extrinsic": "Ext only", "ext_int": "Ext + Int"}


def _table(out: Path, name: str, df: pd.DataFrame, md: str) -> tuple[str, str]:
    df.to_csv(out / f"{name}.csv", index=False)
    (out / f"{name}.md").write_text(md)
    return name, md


def build(study: Study, out: Path, reps: int = 2000, pdf: bool = False) -> dict[str, list]:
    """Write the tables (CSV + Markdown), the figures (PNG, and PDF if asked) and report.md into `out`.

    Returns the paths written, and `issues`: the study's own (load.py) then each table's notes on
    what it left out, in the report's fixed order of tables, whatever ran before."""
    out.mkdir(parents=True, exist_ok=True)
    with _drawing(study, out, pdf) as drawn:
        sections, notes = _tables(study, out, reps)  # while the figures draw
        figures = [(spec.name, spec.caption) for spec, done in zip(FIGURES, drawn(), strict=True) if done]
    issues = list(dict.fromkeys(study.issues + notes))
    (out / "report.md").write_text(_page(study, issues, sections, figures, pdf))
    return {
        "tables": sorted(out.glob("*.csv")),
        "figures": sorted(out.glob("*.png")) + sorted(out.glob("*.pdf")),
        "report": [out / "report.md"],
        "issues": issues,
    }


def _tables(study: Study, out: Path, reps: int) -> tuple[list[tuple[str, str]], list[str]]:
    """Each table as CSV and Markdown in `out`; (name, Markdown) for the report page, and the tables' notes."""
    methods = set(study.finished().method)
    sections: list[tuple[str, str]] = []
    notes: list[str] = []
    finals = tables.final_returns(study)
    sections.append(_table(out, "final_returns", finals, render.by_game_md(finals)))
    if tables.RANDOM in methods and methods - {tables.RANDOM}:
        wins = tables.win_rates(study)
        md = render.win_rates_md(wins) + _paper_win_rates(study, wins)
        sections.append(_table(out, "win_rates", wins, f"{tables.EQUAL_FRAMES}\n\n{md}"))
        learners = sorted(methods - {tables.RANDOM})
        details = [tables.compare(study, m, tables.RANDOM) for m in learners]
        notes += [note for m in learners for note in tables.comparison_notes(study, m, tables.RANDOM)]
        pd.concat([d for d in details if not d.empty] or details[:1]).to_csv(out / "win_rates_by_game.csv", index=False)
        agg = tables.aggregate(study, reps=reps)
        notes += tables.normalisation_notes(study)
        sections.append(_table(out, "iqm", agg, f"{tables.EQUAL_FRAMES}\n\n{render.aggregate_md(agg)}"))
    if {"idf", "rf"} <= methods:
        notes += tables.comparison_notes(study, "idf", "rf")
        h2h = tables.head_to_head(study, "idf", "rf")
        poi = tables.improvement(study, "idf", "rf")
        h2h["p_improvement"] = poi
        md = render.head_to_head_md(h2h) + f"\nProbability of improvement P(idf > rf) over games: {poi:.2f}\n"
        md += (f"\nThe paper: IDF better than RF on {paper.IDF_BETTER_THAN_RF:.0%} of the games "
               f"({paper.WIN_RATES_BUDGET}); ours: {_budget(study)}.\n")  # fmt: skip
        sections.append(_table(out, "idf_vs_rf", h2h, f"{tables.EQUAL_FRAMES}\n\n{md}"))
    if any(tables.is_sparse_method(m) for m in methods):
        ext = tables.extrinsic_vs_intrinsic(study)
        md = render.by_game_md(ext, SPARSE_LABELS) + _paper_sparse(study, ext)
        sections.append(_table(out, "extrinsic_vs_intrinsic", ext, f"{tables.EQUAL_FRAMES}\n\n{md}"))
    return sections, notes


@contextlib.contextmanager
def _drawing(study: Study, out: Path, pdf: bool) -> Iterator[Callable[[], list[bool]]]:
    """Draws and saves every figure the study calls for; yields the wait for which were drawn. With
    cores to spare, in forked processes that start at once (each inherits the study: nothing is
    pickled), since a 54-panel figure takes seconds to draw and as many to save, and the tables are
    computed meanwhile. Four processes even on two cores: the three 54-panel figures then share the
    cores, where two processes would leave one of them to be drawn after the others."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if cores < 2 or "fork" not in multiprocessing.get_all_start_methods():
        yield lambda: [_draw(study, out, pdf, i) for i in range(len(FIGURES))]
        return
    with multiprocessing.get_context("fork").Pool(4, _adopt, (study, out, pdf)) as pool:
        yield pool.map_async(_draw_in_worker, range(len(FIGURES)), chunksize=1).get


_WORKER: tuple[Study, Path, bool] | None = None  # a drawing process's study, folder and PDF choice, from its parent


def _adopt(study: Study, out: Path, pdf: bool) -> None:
    global _WORKER
    _WORKER = (study, out, pdf)


def _draw_in_worker(index: int) -> bool:
    assert _WORKER is not None
    study, out, pdf = _WORKER
    return _draw(study, out, pdf, index)


def _draw(study: Study, out: Path, pdf: bool, index: int) -> bool:
    spec = FIGURES[index]
    fig = spec.draw(study, **spec.kwargs) if spec.when(study) else None
    if fig is None:
        return False
    for ext in ("png", "pdf") if pdf else ("png",):  # a PDF of a 54-panel figure costs as much as drawing it
        fig.savefig(out / f"{spec.name}.{ext}", dpi=120)
    plt.close(fig)
    return True


def _budget(study: Study) -> str:
    """The study's budget in frames (agent steps x frame skip), as the paper states its own."""
    runs = study.finished()
    if runs.empty or runs.total_steps.isna().all():
        return "budget unknown"
    frames = sorted({int(s) * int(k) for s, k in zip(runs.total_steps, runs.frame_skip, strict=True) if s == s})
    games = runs.env.nunique()
    return f"{games} game{'s' * (games != 1)}, {' / '.join(f'{f:,}' for f in frames)} frames per run"


def _paper_win_rates(study: Study, wins: pd.DataFrame) -> str:
    ours = wins.set_index("method")
    rows = [[m, f"{p['most']:.0%}", f"{ours.win_rate_most[m]:.0%}", f"{p['end']:.0%}", f"{ours.win_rate_end[m]:.0%}"]
            for m, p in paper.WIN_RATES.items() if m in ours.index]  # fmt: skip
    if not rows:
        return ""
    view = pd.DataFrame(rows, columns=["method", "paper: most of training", "ours", "paper: at the end", "ours"])
    return f"\nThe paper ({paper.WIN_RATES_BUDGET}) beside ours ({_budget(study)}):\n\n" + render.markdown(view)


def _paper_sparse(study: Study, ext: pd.DataFrame) -> str:
    games = [g for g in sorted(set(ext.env)) if any(g in paper.SPARSE[m] for m in paper.SPARSE)]
    if not games:
        return ""
    cells = pd.DataFrame(
        [{"env": g, "method": f"{label} (paper)", "cell": render.fmt(*paper.SPARSE[m].get(g, (np.nan,)))}
         for m, label in SPARSE_LABELS.items() for g in games]
    )  # fmt: skip
    table = render.by_game(cells, [f"{label} (paper)" for label in SPARSE_LABELS.values()], "cell")
    return f"\nThe paper ({paper.SPARSE_BUDGET}) beside ours ({_budget(study)}):\n\n" + table


TITLES = {
    "final_returns": "Final extrinsic return per game (mean ± s.e. over seeds)",
    "win_rates": "Win rate against the random agent",
    "iqm": "Interquartile mean of normalised final returns (0 = random, 1 = best method), 95% CI",
    "idf_vs_rf": "IDF against RF, head to head",
    "extrinsic_vs_intrinsic": "Extrinsic only vs extrinsic + intrinsic (mean ± s.e. at the end of the budget)",
}


def _page(study: Study, issues: list[str], sections, figures, pdf: bool) -> str:
    runs = study.runs
    counts = ", ".join(f"{n} {s.lower()}" for s, n in runs.status.value_counts().items()) if len(runs) else "none"
    parents = ", ".join(f"`{p}`" for p in study.parent_run_ids)
    source = f"Source: `{study.uri}`" + (f", parent runs {parents}" if parents else "")
    lines = [f"# {render.escape(study.name)}", "", source, "",
             f"Runs: {len(runs)} ({counts}). Tables and figures use finished runs only.", ""]  # fmt: skip
    lines += ["## Issues", ""] + ([f"- {render.escape(i)}" for i in issues] or ["- none"]) + [""]
    for name, md in sections:
        lines += [f"## {TITLES.get(name, name)}", "", md, f"([{name}.csv]({name}.csv))", ""]
    for name, caption in figures:
        lines += [f"## {caption}", "", f"![{name}]({name}.png)", ""] + ([f"([PDF]({name}.pdf))", ""] if pdf else [])
    return "\n".join(lines)


def log_to_parents(study: Study, out: Path) -> list[str]:
    """Attach the folder to each sweep's parent run (artifacts under analysis/), so the dashboard shows it."""
    client = MlflowClient(study.uri)
    for parent in study.parent_run_ids:
        client.log_artifacts(parent, str(out), "analysis")
    return study.parent_run_ids
