"""The paper's tables, as tidy numeric frames (CSV); their Markdown is analysis/render.py.

Final value of a run = the last point of its curve for the metric (by default `ext/return_mean`,
the mean raw score of its last 100 episodes), i.e. at the end of its budget.

Comparisons are made at equal frames (EQUAL_FRAMES): where the compared methods' budgets differ on
a game, every method's value there is its last point at or before the shortest budget, never a
longer run's end set against a shorter run's.
"""

from __future__ import annotations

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
from curiosity.schema import EXT_RETURN_MEAN

RANDOM = "random"
EQUAL_FRAMES = (
    "Compared at equal frames: where the methods' budgets differ on a game, each method's value there "
    "is taken at the shortest budget (its last point at or before it)."
)


def final_values(study: Study, metric: str = EXT_RETURN_MEAN, at: dict[str, float] | None = None) -> pd.DataFrame:
    """One row per finished run: env, method, seed and the run's final value of `metric`; where `at`
    gives a game a frame budget, its value at that budget (its last point at or before it)."""
    sel = study.of_metric(metric)
    runs = study.finished()[["run_id", "env", "method", "seed"]]
    if at:
        limit = sel.run_id.map(runs.set_index("run_id").env.map(at)).fillna(np.inf)
        sel = sel[sel.frames <= limit]
    last = sel.sort_values("step").groupby("run_id").value.last().rename("final")
    return runs.merge(last, left_on="run_id", right_index=True, how="inner")


def budgets(study: Study, methods, metric: str = EXT_RETURN_MEAN) -> dict[str, dict[str, float]]:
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


def equal_frames(study: Study, methods, metric: str = EXT_RETURN_MEAN) -> dict[str, float]:
    """game -> the frame budget these methods are compared at: the shortest of theirs
    (checks.unequal_budgets lists the games where budgets differ)."""
    return {env: min(ends.values()) for env, ends in budgets(study, methods, metric).items()}


def final_returns(study: Study, metric: str = EXT_RETURN_MEAN, at: dict[str, float] | None = None) -> pd.DataFrame:
    """Per game and method: mean, standard error and number of seeds of the final value (at `at`, if given)."""
    rows = []
    for (env, method), group in final_values(study, metric, at).groupby(["env", "method"]):
        mean, se, n = mean_se(group.final.values)
        rows.append({"env": env, "method": method, "mean": float(mean), "se": float(se), "seeds": int(n)})
    return pd.DataFrame(rows, columns=["env", "method", "mean", "se", "seeds"])


def _mean_curve(study: Study, env: str, method: str, metric: str, grid: np.ndarray) -> np.ndarray:
    return mean_se(on_grid(study.by_run(metric), study.cell(env, method), grid))[0]


def _both_ran(study: Study, a: str, b: str) -> list[str]:
    runs = study.finished()
    return sorted(set(runs[runs.method == a].env) & set(runs[runs.method == b].env))


def _mean_curves(study: Study, env: str, a: str, b: str, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a's and b's mean curves on the common frame grid of their runs on `env`, and where both are defined."""
    grid = grid_of(study.by_run(metric), study.cell(env, a) + study.cell(env, b))
    ca, cb = _mean_curve(study, env, a, metric, grid), _mean_curve(study, env, b, metric, grid)
    return ca, cb, ~np.isnan(ca) & ~np.isnan(cb)


def compare(study: Study, a: str, b: str, metric: str = EXT_RETURN_MEAN) -> pd.DataFrame:
    """Per game where both methods ran: is `a` better than `b` (by the mean over seeds)?

    `most`: the fraction of the common frame grid on which a's mean curve is above b's; a is better
    'for the majority of training' when that exceeds one half. `end`: a's mean value at the end of
    the shorter budget is above b's (EQUAL_FRAMES). Ties are not wins. A game where the two share no
    grid point is left out (`comparison_notes` says which): an undefined comparison is not a loss.
    """
    at = equal_frames(study, [a, b], metric)
    finals = final_returns(study, metric, at).set_index(["env", "method"])
    rows = []
    for env in _both_ran(study, a, b):
        ca, cb, both = _mean_curves(study, env, a, b, metric)
        if not both.any() or (env, a) not in finals.index or (env, b) not in finals.index:
            continue  # no common point, or no episode finished in one of them: nothing to compare
        most = float(np.mean(ca[both] > cb[both]))
        fa, fb = finals.loc[(env, a), "mean"], finals.loc[(env, b), "mean"]
        rows.append(
            {"env": env, "a": a, "b": b, "frac_above": most, "better_most": bool(most > 0.5),
             "final_a": fa, "final_b": fb, "better_end": bool(fa > fb), "frames": at[env]}
        )  # fmt: skip
    return pd.DataFrame(
        rows, columns=["env", "a", "b", "frac_above", "better_most", "better_end", "final_a", "final_b", "frames"]
    )


def comparison_notes(study: Study, a: str, b: str, metric: str = EXT_RETURN_MEAN) -> list[str]:
    """One line per game that `compare(study, a, b)` leaves out because the two share no point of its grid."""
    notes = []
    for env in _both_ran(study, a, b):
        ca, _, both = _mean_curves(study, env, a, b, metric)
        if len(ca) and not both.any():  # an empty grid: no episode finished, which final_returns shows
            notes.append(f"{env}: {a} and {b} share no point of the common frame grid; left out of {a} vs {b}")
    return notes


def win_rates(study: Study, metric: str = EXT_RETURN_MEAN) -> pd.DataFrame:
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


def head_to_head(study: Study, a: str = "idf", b: str = "rf", metric: str = EXT_RETURN_MEAN) -> pd.DataFrame:
    detail = compare(study, a, b, metric)
    if detail.empty:
        return pd.DataFrame(columns=["a", "b", "games", "wins_most", "win_rate_most", "wins_end", "win_rate_end"])
    return pd.DataFrame(
        [{"a": a, "b": b, "games": len(detail),
          "wins_most": int(detail.better_most.sum()), "win_rate_most": detail.better_most.mean(),
          "wins_end": int(detail.better_end.sum()), "win_rate_end": detail.better_end.mean()}]
    )  # fmt: skip


def extrinsic_vs_intrinsic(study: Study, metric: str = EXT_RETURN_MEAN) -> pd.DataFrame:
    """The sparse-reward table: mean and standard error over seeds at the end, for extrinsic and ext_int
    (and their variants by setting, e.g. the maze's 'ext_int (feat.kind=idf)'), at equal frames."""
    methods = [m for m in study.finished().method.unique() if is_sparse_method(m)]
    finals = final_returns(study, metric, equal_frames(study, methods, metric))
    return finals[finals.method.map(is_sparse_method)].reset_index(drop=True)


def is_sparse_method(method: str) -> bool:
    return method.split(" (")[0] in ("extrinsic", "ext_int")


NORMALISED = "0 = the random agent, 1 = the best method's mean final score on that game"


def normalisation(study: Study, metric: str = EXT_RETURN_MEAN) -> dict[str, tuple[float, float]]:
    """game -> (random's mean final score, the best method's), for the games a score can be normalised on.

    A game without a random run, or on which no method beats the random agent (random is the best,
    or the only method), has no 0-to-1 scale: it is left out of every normalised score, never mixed
    in as raw game points (`normalisation_notes` says which).
    """
    return {env: scale for env, scale in _scales(study, metric).items() if isinstance(scale, tuple)}


def normalisation_notes(study: Study, metric: str = EXT_RETURN_MEAN) -> list[str]:
    """One line per game that every normalised score leaves out, and why."""
    return [f"{env}: {why}, so no normalised score; left out of the IQM"
            for env, why in _scales(study, metric).items() if isinstance(why, str)]  # fmt: skip


def _scales(study: Study, metric: str) -> dict[str, tuple[float, float] | str]:
    """game -> its (random, best) scale, or why it has none."""
    at = equal_frames(study, study.finished().method.unique(), metric)
    means = final_values(study, metric, at).groupby(["env", "method"]).final.mean()
    scales: dict[str, tuple[float, float] | str] = {}
    for env in sorted(means.index.get_level_values("env").unique()):
        if (env, RANDOM) not in means:
            scales[env] = "no random run"
        elif means[env].max() <= means[(env, RANDOM)]:
            scales[env] = "no method beats the random agent"
        else:
            scales[env] = (float(means[(env, RANDOM)]), float(means[env].max()))
    return scales


def normalized_finals(study: Study, metric: str = EXT_RETURN_MEAN) -> dict[str, dict[str, np.ndarray]]:
    """method -> game -> the seeds' final scores, normalised per game (see `normalisation`)."""
    scales = normalisation(study, metric)
    at = equal_frames(study, study.finished().method.unique(), metric)
    out: dict[str, dict[str, np.ndarray]] = {}
    for (env, method), runs in final_values(study, metric, at).groupby(["env", "method"]):
        if env in scales:
            out.setdefault(method, {})[env] = normalize(runs.final.values, *scales[env])
    return out


def aggregate(study: Study, metric: str = EXT_RETURN_MEAN, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """IQM of normalised final scores over games x seeds, with a stratified-bootstrap 95% interval."""
    scores = normalized_finals(study, metric)
    rows = []
    for method, per_game in sorted(scores.items()):
        point, low, high = stratified_bootstrap_ci(per_game, iqm, reps=reps, seed=seed)
        rows.append({"method": method, "games": len(per_game), "iqm": point, "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows, columns=["method", "games", "iqm", "ci_low", "ci_high"])


def improvement(study: Study, a: str = "idf", b: str = "rf", metric: str = EXT_RETURN_MEAN) -> float:
    """P(a > b) over the games both ran, on final scores at equal frames (normalisation does not change it)."""
    finals = final_values(study, metric, equal_frames(study, [a, b], metric))
    per = {m: {env: g.final.values for env, g in finals[finals.method == m].groupby("env")} for m in (a, b)}
    return probability_of_improvement(per[a], per[b])
