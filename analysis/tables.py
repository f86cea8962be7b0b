"""The paper's tables, as tidy numeric frames (CSV) with a Markdown rendering.

Final value of a run = the last point of its curve for the metric (by default `ext/return_mean`,
the mean raw score of its last 100 episodes), i.e. at the end of its budget.

Comparisons are made at equal frames (EQUAL_FRAMES): where the compared methods' budgets differ on
a game, every method's value there is its last point at or before the shortest budget, never a
longer run's end set against a shorter run's.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from analysis.load import Study
from analysis.stats import (
    grid_of,
    iqm,
    mean_se,
    normalize,
    on_grid,
    probability_of_improvement,
    stratified_bootstrap_ci,
)
from curiosity.schema import RETURN_METRIC

RETURN = RETURN_METRIC
RANDOM = "random"
EQUAL_FRAMES = (
    "Compared at equal frames: where the methods' budgets differ on a game, each method's value there "
    "is taken at the shortest budget (its last point at or before it)."
)


def final_values(study: Study, metric: str = RETURN, at: dict[str, float] | None = None) -> pd.DataFrame:
    """One row per finished run: env, method, seed and the run's final value of `metric`; where `at`
    gives a game a frame budget, its value at that budget (its last point at or before it)."""
    sel = study.of_metric(metric)
    runs = study.finished()[["run_id", "env", "method", "seed"]]
    if at:
        limit = sel.run_id.map(runs.set_index("run_id").env.map(at)).fillna(np.inf)
        sel = sel[sel.frames <= limit]
    last = sel.sort_values("step").groupby("run_id").value.last().rename("final")
    return runs.merge(last, left_on="run_id", right_index=True, how="inner")


def budgets(study: Study, methods, metric: str = RETURN) -> dict[str, dict[str, float]]:
    """game -> method -> the frames its every run reached (the shortest of its runs' ends)."""
    runs = study.finished()
    runs = runs[runs.method.isin(list(methods))]
    sel = study.of_metric(metric)
    sel = sel[sel.run_id.isin(runs.run_id)]
    ends = sel.groupby("run_id").frames.max().rename("end")
    per = runs.merge(ends, left_on="run_id", right_index=True).groupby(["env", "method"]).end.min()
    out: dict[str, dict[str, float]] = {}
    for (env, method), end in per.items():
        out.setdefault(env, {})[method] = float(end)
    return out


def equal_frames(study: Study, methods, metric: str = RETURN) -> dict[str, float]:
    """game -> the frame budget these methods are compared at: the shortest of theirs (load.check lists
    the games where budgets differ)."""
    return {env: min(ends.values()) for env, ends in budgets(study, methods, metric).items()}


def final_returns(study: Study, metric: str = RETURN, at: dict[str, float] | None = None) -> pd.DataFrame:
    """Per game and method: mean, standard error and number of seeds of the final value (at `at`, if given)."""
    rows = []
    for (env, method), group in final_values(study, metric, at).groupby(["env", "method"]):
        mean, se, n = mean_se(group.final.values)
        rows.append({"env": env, "method": method, "mean": float(mean), "se": float(se), "seeds": int(n)})
    return pd.DataFrame(rows, columns=["env", "method", "mean", "se", "seeds"])


def _mean_curve(study: Study, env: str, method: str, metric: str, grid: np.ndarray) -> np.ndarray:
    return mean_se(on_grid(study.by_run(metric), study.cell(env, method), grid))[0]


def compare(study: Study, a: str, b: str, metric: str = RETURN) -> pd.DataFrame:
    """Per game where both methods ran: is `a` better than `b` (by the mean over seeds)?

    `most`: the fraction of the common frame grid on which a's mean curve is above b's; a is better
    'for the majority of training' when that exceeds one half. `end`: a's mean value at the end of
    the shorter budget is above b's (EQUAL_FRAMES). Ties are not wins. A game where the two share no
    grid point is left out (and listed in the study's issues): an undefined comparison is not a loss.
    """
    runs = study.finished()
    at = equal_frames(study, [a, b], metric)
    finals = final_returns(study, metric, at).set_index(["env", "method"])
    rows = []
    for env in sorted(set(runs[runs.method == a].env) & set(runs[runs.method == b].env)):
        grid = grid_of(study.by_run(metric), study.cell(env, a) + study.cell(env, b))
        ca, cb = _mean_curve(study, env, a, metric, grid), _mean_curve(study, env, b, metric, grid)
        both = ~np.isnan(ca) & ~np.isnan(cb)
        if len(grid) and not both.any():  # undefined, which is not a loss: the game leaves this comparison, said so
            note = f"{env}: {a} and {b} share no point of the common frame grid; left out of {a} vs {b}"
            if note not in study.issues:
                study.issues.append(note)
            continue
        if (env, a) not in finals.index or (env, b) not in finals.index:
            continue  # no episode finished in one of them: nothing to compare
        most = float(np.mean(ca[both] > cb[both]))
        fa, fb = finals.loc[(env, a), "mean"], finals.loc[(env, b), "mean"]
        rows.append(
            {"env": env, "a": a, "b": b, "frac_above": most, "better_most": bool(most > 0.5),
             "final_a": fa, "final_b": fb, "better_end": bool(fa > fb), "frames": at[env]}
        )  # fmt: skip
    return pd.DataFrame(
        rows, columns=["env", "a", "b", "frac_above", "better_most", "better_end", "final_a", "final_b", "frames"]
    )


def win_rates(study: Study, metric: str = RETURN) -> pd.DataFrame:
    """For each method: on how many games it beats the random agent, under both of the paper's definitions."""
    methods = sorted(m for m in study.finished().method.unique() if m != RANDOM)
    rows = []
    for method in methods:
        detail = compare(study, method, RANDOM, metric)
        if detail.empty:
            continue
        n = len(detail)
        rows.append(
            {"method": method, "games": n,
             "wins_most": int(detail.better_most.sum()), "win_rate_most": detail.better_most.mean(),
             "wins_end": int(detail.better_end.sum()), "win_rate_end": detail.better_end.mean()}
        )  # fmt: skip
    return pd.DataFrame(rows, columns=["method", "games", "wins_most", "win_rate_most", "wins_end", "win_rate_end"])


def head_to_head(study: Study, a: str = "idf", b: str = "rf", metric: str = RETURN) -> pd.DataFrame:
    detail = compare(study, a, b, metric)
    if detail.empty:
        return pd.DataFrame(columns=["a", "b", "games", "wins_most", "win_rate_most", "wins_end", "win_rate_end"])
    return pd.DataFrame(
        [{"a": a, "b": b, "games": len(detail),
          "wins_most": int(detail.better_most.sum()), "win_rate_most": detail.better_most.mean(),
          "wins_end": int(detail.better_end.sum()), "win_rate_end": detail.better_end.mean()}]
    )  # fmt: skip


def extrinsic_vs_intrinsic(study: Study, metric: str = RETURN) -> pd.DataFrame:
    """The sparse-reward table: mean and standard error over seeds at the end, for extrinsic and ext_int
    (and their variants by setting, e.g. the maze's 'ext_int (feat.kind=idf)'), at equal frames."""
    methods = [m for m in study.finished().method.unique() if is_sparse_method(m)]
    finals = final_returns(study, metric, equal_frames(study, methods, metric))
    return finals[finals.method.map(is_sparse_method)].reset_index(drop=True)


def is_sparse_method(method: str) -> bool:
    return method.split(" (")[0] in ("extrinsic", "ext_int")


NORMALISED = "0 = the random agent, 1 = the best method's mean final score on that game"


def normalisation(study: Study, metric: str = RETURN) -> dict[str, tuple[float, float]]:
    """game -> (random's mean final score, the best method's), for the games a score can be normalised on.

    A game without a random run, or on which no method beats the random agent (random is the best,
    or the only method), has no 0-to-1 scale: it is left out of every normalised score, never mixed
    in as raw game points, and listed in the study's issues.
    """
    at = equal_frames(study, study.finished().method.unique(), metric)
    means = final_values(study, metric, at).groupby(["env", "method"]).final.mean()
    scales = {}
    for env in sorted(means.index.get_level_values("env").unique()):
        if (env, RANDOM) not in means:
            note = f"{env}: no random run, so no normalised score; left out of the IQM"
        elif means[env].max() <= means[(env, RANDOM)]:
            note = f"{env}: no method beats the random agent, so no normalised score; left out of the IQM"
        else:
            scales[env] = (float(means[(env, RANDOM)]), float(means[env].max()))
            continue
        if note not in study.issues:
            study.issues.append(note)
    return scales


def normalized_finals(study: Study, metric: str = RETURN) -> dict[str, dict[str, np.ndarray]]:
    """method -> game -> the seeds' final scores, normalised per game (see `normalisation`)."""
    scales = normalisation(study, metric)
    at = equal_frames(study, study.finished().method.unique(), metric)
    out: dict[str, dict[str, np.ndarray]] = {}
    for (env, method), runs in final_values(study, metric, at).groupby(["env", "method"]):
        if env in scales:
            out.setdefault(method, {})[env] = normalize(runs.final.values, *scales[env])
    return out


def aggregate(study: Study, metric: str = RETURN, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """IQM of normalised final scores over games x seeds, with a stratified-bootstrap 95% interval."""
    scores = normalized_finals(study, metric)
    rows = []
    for method, per_game in sorted(scores.items()):
        point, low, high = stratified_bootstrap_ci(per_game, iqm, reps=reps, seed=seed)
        rows.append({"method": method, "games": len(per_game), "iqm": point, "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows, columns=["method", "games", "iqm", "ci_low", "ci_high"])


def improvement(study: Study, a: str = "idf", b: str = "rf", metric: str = RETURN) -> float:
    """P(a > b) over the games both ran, on final scores at equal frames (normalisation does not change it)."""
    finals = final_values(study, metric, equal_frames(study, [a, b], metric))
    per = {m: {env: g.final.values for env, g in finals[finals.method == m].groupby("env")} for m in (a, b)}
    return probability_of_improvement(per[a], per[b])


# -- rendering ----------------------------------------------------------------------------------------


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


def win_rates_md(df: pd.DataFrame) -> str:
    view = pd.DataFrame(
        {"method": df.method,
         "beats random for most of training": [pct(w, g) for w, g in zip(df.wins_most, df.games, strict=True)],
         "beats random at the end": [pct(w, g) for w, g in zip(df.wins_end, df.games, strict=True)]}
    )  # fmt: skip
    return markdown(view)


def head_to_head_md(df: pd.DataFrame) -> str:
    view = pd.DataFrame(
        {"comparison": [f"{a} vs {b}" for a, b in zip(df.a, df.b, strict=True)],
         "better for most of training": [pct(w, g) for w, g in zip(df.wins_most, df.games, strict=True)],
         "better at the end": [pct(w, g) for w, g in zip(df.wins_end, df.games, strict=True)]}
    )  # fmt: skip
    return markdown(view)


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
