"""The tables as Markdown (report.md and each table's .md): every name escaped so it shows as spelled,
numbers as 'mean ± se', wins as 'w/g (p%)', games as columns or, past a few, as rows."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from analysis.tables import NORMALISED


def fmt(mean: float, se: float | None = None) -> str:
    if mean is None or np.isnan(mean):
        return "–"
    text = f"{mean:.2f}"
    return text if se is None or np.isnan(se) else f"{text} ± {se:.2f}"


# Characters that would change how a cell renders (a `|` ends the cell; `*`, `_`, `[`, `<`, `$`, ...
# start emphasis, links, HTML or math): backslash-escaped, so a game or method name shows as spelled.
MARKDOWN_SPECIAL = re.compile(r"([\\`*_\[\]<>|~&$])")
GAMES_AS_COLUMNS = 8  # up to this many games a row per method; beyond, a row per game (the paper's appendix)


def escape(text) -> str:
    """`text` as Markdown shows it verbatim, on one line."""
    return MARKDOWN_SPECIAL.sub(r"\\\1", " ".join(str(text).split()))


def markdown(df: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table, every header and cell escaped (no extra dependency)."""
    if df.empty:
        return "_(no data)_\n"
    cols = [escape(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(escape(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def by_game(cells: pd.DataFrame, rows: list[str], value: str) -> str:
    """Long (env, method, `value`) rows as a table: a row per method (in the order of `rows`) and a
    column per game, or past GAMES_AS_COLUMNS games a row per game and a column per method, so that
    no line grows with the number of games."""
    if cells.empty:
        return markdown(cells)
    if cells.env.nunique() <= GAMES_AS_COLUMNS:
        wide = cells.pivot(index="method", columns="env", values=value).reindex(rows)
        return markdown(wide.fillna("–").reset_index())
    tall = cells.pivot(index="env", columns="method", values=value).reindex(columns=rows)
    return markdown(tall.fillna("–").reset_index().rename(columns={"env": "game"}))


def pct(wins: int, games: int) -> str:
    return f"{wins}/{games} ({100.0 * wins / games:.0f}%)" if games else "–"


def _wins_md(first: dict, df: pd.DataFrame, verb: str) -> str:
    """`first` (the rows' names), then the wins under both of the paper's definitions, as 'w/g (p%)'."""
    wins = {f"{verb} for most of training": df.wins_most, f"{verb} at the end": df.wins_end}
    view = {name: [pct(w, g) for w, g in zip(won, df.games, strict=True)] for name, won in wins.items()}
    return markdown(pd.DataFrame({**first, **view}))


def win_rates_md(df: pd.DataFrame) -> str:
    return _wins_md({"method": df.method}, df, "beats random")


def head_to_head_md(df: pd.DataFrame) -> str:
    return _wins_md({"comparison": [f"{a} vs {b}" for a, b in zip(df.a, df.b, strict=True)]}, df, "better")


def by_game_md(df: pd.DataFrame, labels: dict[str, str] | None = None) -> str:
    """'mean ± se' per method and game (methods as rows: the paper's layout for the sparse table)."""
    if df.empty:
        return markdown(df)
    label = (labels or {}).get
    cells = df.assign(cell=[fmt(m, s) for m, s in zip(df["mean"], df.se, strict=True)],
                      method=[label(m, m) for m in df.method])  # fmt: skip
    return by_game(cells, [label(m, m) for m in sorted(set(df.method))], "cell")


def aggregate_md(df: pd.DataFrame) -> str:
    view = pd.DataFrame(
        {"method": df.method, "games": df.games,
         "IQM (normalised)": [f"{p:.2f} [{lo:.2f}, {hi:.2f}]"
                              for p, lo, hi in zip(df.iqm, df.ci_low, df.ci_high, strict=True)]}
    )  # fmt: skip
    note = (f"Normalised: {NORMALISED}. Games without a random run, or where no method beats it, are "
            "left out (listed under Issues).\n\n")  # fmt: skip
    return note + markdown(view)
