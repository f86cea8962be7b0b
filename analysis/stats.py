"""The statistics of the study, implemented here and tested against hand-computed values.

- Seeds' curves are aligned on a common frame grid (linear interpolation, never extrapolated),
  then averaged; the band is the standard error of the mean over seeds, as in the paper.
- Across games: interquartile mean (IQM) of normalised scores with percentile confidence intervals
  from a stratified bootstrap (seeds resampled within each game), and the probability of
  improvement; these are rliable's definitions (Agarwal et al. 2021), reimplemented because
  rliable 1.2 does not import with pandas 3.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def frame_grid(curves: pd.DataFrame, runs: list[str], points: int = 100) -> np.ndarray:
    """`points` frames from 0 to the shortest of these runs' last frames (so every run covers the grid's end)."""
    ends = curves[curves.run_id.isin(runs)].groupby("run_id").frames.max()
    if ends.empty:
        return np.array([])
    return np.linspace(0.0, float(ends.min()), points)


def grid_of(by_run: dict, runs: list[str], points: int = 100) -> np.ndarray:
    """frame_grid of curves split by run (analysis.load.Study.by_run)."""
    ends = [by_run[r][0][-1] for r in runs if r in by_run and len(by_run[r][0])]
    return np.linspace(0.0, float(min(ends)), points) if ends else np.array([])


def interpolate(frames: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of a curve onto `grid`; NaN outside the curve's first and last frames."""
    frames, values = np.asarray(frames, float), np.asarray(values, float)
    if len(frames) == 0:
        return np.full(len(grid), np.nan)
    order = np.argsort(frames)
    frames, values = frames[order], values[order]
    out = np.interp(grid, frames, values)
    out[(grid < frames[0]) | (grid > frames[-1])] = np.nan
    return out


def aligned(curves: pd.DataFrame, runs: list[str], metric: str, grid: np.ndarray) -> np.ndarray:
    """(len(runs), len(grid)) values of `metric` for each run on the grid."""
    sel = curves[(curves.metric == metric) & curves.run_id.isin(runs)]
    return on_grid({rid: (g.frames.values, g.value.values) for rid, g in sel.groupby("run_id")}, runs, grid)


def on_grid(by_run: dict, runs: list[str], grid: np.ndarray) -> np.ndarray:
    """aligned() of curves split by run (analysis.load.Study.by_run): a run without a curve is all NaN."""
    empty = (np.array([]), np.array([]))
    curves = [by_run.get(r, empty) for r in runs]
    return np.stack([interpolate(x, v, grid) for x, v in curves]) if runs else np.empty((0, len(grid)))


def mean_se(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, standard error of the mean (std with ddof=1 / sqrt(n)) and n over the non-NaN entries.

    With one value the standard error is NaN: there is no band to draw, rather than a band of zero.
    """
    values = np.asarray(values, float)
    n = np.sum(~np.isnan(values), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(values, axis=axis) / n
        centred = np.where(np.isnan(values), 0.0, values - np.expand_dims(mean, axis))
        var = np.sum(centred**2, axis=axis) / (n - 1)
        se = np.sqrt(var / n)
    mean = np.where(n > 0, mean, np.nan)
    se = np.where(n > 1, se, np.nan)
    return mean, se, n


def iqm(x: np.ndarray, axis: int | None = None):
    """Interquartile mean: the mean of the middle 50% after dropping floor(n/4) values at each end
    (scipy.stats.trim_mean(x, 0.25), which rliable's aggregate_iqm uses), over all runs x games; with
    `axis`, of each slice along it (every bootstrap resample at once)."""
    x = np.sort(np.asarray(x, float).ravel() if axis is None else np.moveaxis(np.asarray(x, float), axis, -1), -1)
    n = x.shape[-1]
    k = int(0.25 * n)
    out = np.mean(x[..., k : n - k], axis=-1)
    return float(out) if axis is None else out


def stratified_bootstrap_ci(
    scores: dict[str, np.ndarray], statistic=iqm, reps: int = 2000, size: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high) of `statistic` over all runs of all games; runs are resampled within each game.

    `scores` maps game -> 1-D array of that game's run scores (its seeds), as rliable's
    StratifiedBootstrap does; the interval is the percentile interval of `size`. `statistic(x, axis=-1)`
    reduces each resample (a row). All resamples are drawn in one call, with the draws a loop of one
    `rng.integers(0, n, n)` per game per resample would make, in its order (tests/analysis/test_stats.py;
    a resample's mean may differ from that loop's in the last bit: numpy sums a matrix's rows in
    another order).
    """
    rng = np.random.default_rng(seed)
    games = [np.asarray(v, float) for v in scores.values() if len(v)]
    values = np.concatenate(games)
    point = float(statistic(values))
    sizes = np.array([len(g) for g in games])
    bounds = np.repeat(sizes, sizes)  # each position draws among its own game's runs
    offsets = np.repeat(np.cumsum(sizes) - sizes, sizes)
    draws = rng.integers(0, np.broadcast_to(bounds, (reps, len(values))))
    stats = statistic(values[draws + offsets], axis=-1)
    tail = (1.0 - size) / 2.0 * 100.0
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return point, float(low), float(high)


def probability_of_improvement(x: dict[str, np.ndarray], y: dict[str, np.ndarray]) -> float:
    """P(X > Y): per game, the Mann-Whitney U statistic / (n_x n_y) (ties count 1/2), averaged over games."""
    per_game = []
    for game in x.keys() & y.keys():
        a, b = np.asarray(x[game], float), np.asarray(y[game], float)
        if len(a) and len(b):
            greater = (a[:, None] > b[None, :]).sum() + 0.5 * (a[:, None] == b[None, :]).sum()
            per_game.append(greater / (len(a) * len(b)))
    return float(np.mean(per_game)) if per_game else float("nan")


def normalize(score: np.ndarray | float, random: float, best: float) -> np.ndarray:
    """0 = the random agent, 1 = the best mean final score of any method in the study on that game.

    Only defined when best > random (analysis.tables.normalisation leaves the other games out).
    """
    if not best > random:
        raise ValueError(f"no 0-to-1 scale: the best score {best} does not exceed the random agent's {random}")
    return (np.asarray(score, float) - random) / (best - random)
