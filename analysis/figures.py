"""The paper's figures: one panel per environment, one line per method, standard-error bands.

Every figure is `panels(study, metric)` or `iqm_curves(study)`; FIGURES lists what the CLI draws.
A new environment family (Mario, two-player Pong, ...) plugs in by logging the same metrics, or
by adding a FigureSpec for its own metric (e.g. episode length for two-player Pong).
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from analysis.load import Study  # noqa: E402
from analysis.stats import grid_of, iqm, mean_se, normalize, on_grid, stratified_bootstrap_ci  # noqa: E402
from analysis.tables import RANDOM, normalisation  # noqa: E402
from curiosity.schema import (  # noqa: E402
    BOUNCES,
    DISPLACEMENT,
    DISTANCE,
    EXT_LENGTH_MEAN,
    EXT_RETURN_BEST,
    EXT_RETURN_MEAN,
    EXT_ROLLOUT_REWARD,
    LEVELS,
    ROOMS_PER_EPISODE,
    SUCCESS,
    TV_PRESSES,
    VISITED_ROOMS,
    env_metric,
)

COLORS = {"pixels": "tab:green", "rf": "tab:blue", "idf": "tab:orange", "vae": "tab:purple",
          "random": "tab:gray", "extrinsic": "tab:red", "ext_int": "tab:brown"}  # fmt: skip
LABELS = {EXT_RETURN_MEAN: "extrinsic return", EXT_RETURN_BEST: "best extrinsic return",
          EXT_LENGTH_MEAN: "episode length", env_metric(VISITED_ROOMS): "rooms visited"}  # fmt: skip
ORDER = ["pixels", "rf", "idf", "vae", "extrinsic", "ext_int", "random"]


def _methods(study: Study, methods: list[str] | None) -> list[str]:
    present = set(study.finished().method)
    chosen = [
        m for m in (methods or sorted(present, key=lambda m: (ORDER.index(m) if m in ORDER else 99, m))) if m in present
    ]
    return chosen


DASHES = ["-", "--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1))]
SPARE_COLORS = ["tab:olive", "tab:cyan", "tab:pink", "black", "gold", "navy", "teal", "maroon"]


def _styles(methods: list[str]) -> dict[str, dict]:
    """One colour and dash per method, for the whole figure (so a method looks the same on every panel):
    the base method's colour, with another dash for each variant of it (rf from 1-1, rf
    (scale.num_envs=2048)); spare colours for methods without one, or past DASHES' variants."""
    styles: dict[str, dict] = {}
    spare = iter(SPARE_COLORS * (1 + len(methods) // len(SPARE_COLORS)))
    variants: dict[str, int] = {}
    for method in methods:
        base = method.split(" ")[0]
        k = variants.get(base, 0)
        variants[base] = k + 1
        color = COLORS.get(base) if k < len(DASHES) else None
        styles[method] = {"color": color or next(spare), "linestyle": DASHES[k % len(DASHES)]}
    return styles


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 3 if n <= 9 else 6)
    return math.ceil(n / cols), cols


XLABELS = {"frames": "frames (millions)", "grad_updates": "gradient updates"}
XSCALE = {"frames": 1e6}  # the paper's axes count frames in millions


def display_name(study: Study) -> str:
    """The study's name for a title: each sweep's name without its hash (atari48, not atari48-9c691f5ed7ae)."""
    parts = [re.sub(r"-[0-9a-f]{12}$", "", part) for part in study.name.split(" + ")]
    return " + ".join("sweep" if part == "config" else part for part in parts)


class _InView(MaxNLocator):
    """MaxNLocator's ticks less those outside the axis' view. Matplotlib makes a tick object (two
    lines, two labels) for every location its locator gives and draws only those in view: on these
    panels a third of them, and making ticks is a large part of what a 54-panel figure costs."""

    def __call__(self):
        low, high = sorted(self.axis.get_view_interval())
        slack = 1e-9 * (high - low)  # wider than the closeness Matplotlib's own in-view test allows
        return [x for x in super().__call__() if low - slack <= x <= high + slack]


def _axes_style(ax, x: str, metric: str) -> None:
    ax.set_xlabel(XLABELS.get(x, x), fontsize=8)
    ax.set_ylabel(LABELS.get(metric, metric), fontsize=8)
    ax.tick_params(labelsize=7)
    ax.xaxis.set_major_locator(_InView(nbins=4))  # a few short labels: they never overlap
    ax.yaxis.set_major_locator(_InView(nbins=5))


def _plot_mean(ax, grid: np.ndarray, mean: np.ndarray, se: np.ndarray, n: np.ndarray, label: str, style: dict) -> Any:
    """The mean with its band; markers when it has too few points to show as a line; the seed count
    written where it changes along x (a run that starts later, a NaN), and at the start when the
    curve starts on fewer seeds than it has later. Every grid starts at frame 0, before any run's
    first point: a curve merely starting is not a change."""
    few = np.isfinite(mean).sum() <= 2
    [line] = ax.plot(grid, mean, label=label, lw=1.5, marker="o" if few else None, ms=4, **style)
    if np.isfinite(se).any():
        ax.fill_between(grid, mean - se, mean + se, color=style["color"], alpha=0.25, lw=0)
    marks = [i for i in np.flatnonzero(np.diff(n) != 0) + 1 if n[i - 1] > 0]
    start = np.flatnonzero(n > 0)
    if len(start) and n[start[0]] < n.max():
        marks.insert(0, start[0])
    for i in marks:
        if n[i] > 0 and np.isfinite(mean[i]):
            ax.annotate(f"n={int(n[i])}", (grid[i], mean[i]), fontsize=6, color=style["color"])
    return line


def _seeds_label(method: str, counts: set[int]) -> str:
    """A legend entry: the method and its number of seeds (a range where panels differ)."""
    low, high = min(counts), max(counts)
    return f"{method} (n={low})" if low == high else f"{method} (n={low}-{high})"


def panels(
    study: Study, metric: str = EXT_RETURN_MEAN, methods: list[str] | None = None, points: int = 100, x: str = "frames"
):
    """Mean of `metric` over seeds vs `x` (frames, or grad_updates) with +-1 standard-error bands; a panel per env."""
    runs = study.finished()
    methods = _methods(study, methods)
    envs = sorted(runs[runs.method.isin(methods)].env.unique())
    drawn = study.by_run(metric, x)  # a run without a point of this metric is neither drawn nor counted
    with_points = set(runs.env[runs.run_id.isin(drawn)])
    envs = [e for e in envs if e in with_points]
    if not envs:
        return None
    rows, cols = _grid(len(envs))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.6 * rows), squeeze=False)
    styles = _styles(methods)
    handles: dict[str, Any] = {}  # method -> its first line, for the figure's one legend
    seeds: dict[str, set[int]] = {}  # method -> its run count on each panel it is drawn on
    for ax, env in zip(axes.flat, envs, strict=False):  # the grid may have spare axes
        for method in methods:
            ids = [i for i in study.cell(env, method) if i in drawn]
            if not ids:
                continue
            grid = grid_of(drawn, ids, points)
            mean, se, n = mean_se(on_grid(drawn, ids, grid))
            line = _plot_mean(ax, grid / XSCALE.get(x, 1.0), mean, se, n, f"{method} (n={len(ids)})", styles[method])
            handles.setdefault(method, line)
            seeds.setdefault(method, set()).add(len(ids))
        ax.set_title(env, fontsize=10)
        _axes_style(ax, x, metric)
    for ax in axes.flat[len(envs) :]:
        ax.set_visible(False)
    by_label = {_seeds_label(method, seeds[method]): handle for method, handle in handles.items()}
    fig.legend(
        list(by_label.values()),
        list(by_label.keys()),
        loc="lower center",
        ncol=min(4, len(by_label)),
        frameon=False,
        fontsize=8,
    )
    title = textwrap.wrap(f"{display_name(study)}: {LABELS.get(metric, metric)} (mean ± s.e. over seeds)",
                          width=int(38 * cols))  # fmt: skip
    _layout(fig, title, legend_rows=math.ceil(len(by_label) / 4))  # never wider than the figure
    return fig


TITLE_GAP = 0.1  # inches above the figure's title


def _layout(fig, title: list[str], legend_rows: int) -> None:
    """The title at the top, the legend at the bottom, and room between for each panel's title and
    labels, in inches, as tight_layout would leave it, without its measuring pass (seconds on a figure
    of 54 panels). The title is placed in inches too: Matplotlib's default (2 % of the height below the
    top) sinks it into the first row's panel titles on a figure of 9 rows."""
    width, height = fig.get_size_inches()
    fig.suptitle("\n".join(title), fontsize=11, y=1 - TITLE_GAP / height)
    rows, cols = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
    top, bottom = TITLE_GAP + 0.25 * len(title) + 0.4, 0.5 + 0.22 * legend_rows  # the title, then a panel's title
    panel_w = (width - 0.55 - 0.15 - 0.6 * (cols - 1)) / cols
    panel_h = (height - top - bottom - 0.8 * (rows - 1)) / rows
    fig.subplots_adjust(left=0.55 / width, right=1 - 0.15 / width, top=1 - top / height, bottom=bottom / height,
                        wspace=0.6 / panel_w, hspace=0.8 / panel_h)  # fmt: skip


def iqm_curves(study: Study, metric: str = EXT_RETURN_MEAN, points: int = 40, reps: int = 500, seed: int = 0):
    """IQM over games x seeds of the normalised score vs frames, with stratified-bootstrap 95% bands.

    Normalisation per game (0 = random agent, 1 = best method's mean final score); games without a
    random baseline are left out. Needs every game to share the frame budget (grid = shortest run).
    """
    runs = study.finished()
    scales = normalisation(study, metric)
    envs = sorted(scales)
    methods = [m for m in _methods(study, None) if m != RANDOM]
    if not envs or not methods:
        return None
    drawn = study.by_run(metric)
    grid = grid_of(drawn, runs[runs.env.isin(envs)].run_id.tolist(), points)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    styles = _styles(methods)
    for method in methods:
        per_game, count = {}, 0
        for env in envs:
            ids = [i for i in study.cell(env, method) if i in drawn]
            if ids:
                per_game[env] = normalize(on_grid(drawn, ids, grid), *scales[env])  # (seeds, points)
                count += len(ids)
        if not per_game:
            continue
        point, low, high = np.full(len(grid), np.nan), np.full(len(grid), np.nan), np.full(len(grid), np.nan)
        for j in range(len(grid)):
            scores = {g: v[:, j][~np.isnan(v[:, j])] for g, v in per_game.items()}
            scores = {g: s for g, s in scores.items() if len(s)}
            if scores:
                point[j], low[j], high[j] = stratified_bootstrap_ci(scores, iqm, reps=reps, seed=seed)
        games = len(per_game)
        label = f"{method} ({games} game{'s' * (games != 1)}, {count} run{'s' * (count != 1)})"
        ax.plot(grid / XSCALE["frames"], point, label=label, **styles[method])
        ax.fill_between(grid / XSCALE["frames"], low, high, color=styles[method]["color"], alpha=0.25, lw=0)
    _axes_style(ax, "frames", metric)
    ax.set_ylabel("IQM normalised score", fontsize=8)
    title = f"{display_name(study)}: IQM over {len(envs)} games (95% CI)"
    ax.set_title("\n".join(textwrap.wrap(title, width=45)), fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    return fig


def varies(key: str):
    """A figure condition: the study's finished runs differ in this config value (e.g. scale.num_envs)."""

    def check(study: Study) -> bool:
        runs = study.finished()
        return f"config.{key}" in runs and runs[f"config.{key}"].nunique() > 1

    return check


def plays(env: str):
    """A figure condition: the study has finished runs of this env (its tag, e.g. Juggling)."""
    return lambda study: bool((study.finished().env == env).any())


@dataclass
class FigureSpec:
    name: str
    caption: str
    draw: Callable[..., Any]  # (study, **kwargs) -> matplotlib Figure | None (None: nothing to draw for this study)
    kwargs: dict = field(default_factory=dict)
    when: Callable[[Any], bool] = staticmethod(lambda study: True)  # does this study call for the figure


FIGURES = [
    FigureSpec("returns", "Mean extrinsic return vs frames, one panel per environment (Figure 2; the 48-game "
               "figure; Mario's generalisation figure)", panels, {"metric": EXT_RETURN_MEAN}),
    FigureSpec("best_returns", "Best extrinsic return so far (appendix)", panels, {"metric": EXT_RETURN_BEST}),
    FigureSpec("episode_lengths", "Mean episode length (appendix; two-player Pong's rally length)", panels,
               {"metric": EXT_LENGTH_MEAN}),
    FigureSpec("rooms", "Rooms visited so far, over all episodes (Montezuma's Revenge, the 3-D maze)", panels,
               {"metric": env_metric(VISITED_ROOMS)}),
    FigureSpec("levels", "Mario levels reached", panels, {"metric": env_metric(LEVELS)}),
    FigureSpec("success", "3-D maze: share of the last 100 episodes that reached the goal", panels,
               {"metric": env_metric(SUCCESS)}),
    FigureSpec("maze_rooms", "3-D maze: rooms entered per episode (of 9)", panels,
               {"metric": env_metric(ROOMS_PER_EPISODE)}),
    FigureSpec("tv_presses", "3-D maze with the noisy TV: channel changes per episode", panels,
               {"metric": env_metric(TV_PRESSES)}),
    FigureSpec("bounces", "Juggling: bounces on the paddle per episode, last 100 episodes (the paper's Juggling "
               "figure)", panels, {"metric": env_metric(BOUNCES)}),
    FigureSpec("rollout_bounces", "Juggling: bounces on the paddle per env in each rollout", panels,
               {"metric": EXT_ROLLOUT_REWARD}, plays("Juggling")),
    FigureSpec("distance", "Ant: distance travelled along the track per episode (metres, last 100 episodes)", panels,
               {"metric": env_metric(DISTANCE)}),
    FigureSpec("displacement", "Ant: distance from the start in any direction per episode (metres, last 100 "
               "episodes)", panels, {"metric": env_metric(DISPLACEMENT)}),
    FigureSpec("iqm", "IQM of random-normalised returns across games, 95% stratified-bootstrap bands",
               iqm_curves, {"metric": EXT_RETURN_MEAN}),
    FigureSpec("returns_by_updates", "Extrinsic return vs gradient updates, one line per env count (Mario with "
               "large batch)", panels, {"metric": EXT_RETURN_MEAN, "x": "grad_updates"}, varies("scale.num_envs")),
    FigureSpec("best_returns_by_updates", "Best extrinsic return vs gradient updates (appendix, large batch)",
               panels, {"metric": EXT_RETURN_BEST, "x": "grad_updates"}, varies("scale.num_envs")),
]  # fmt: skip
