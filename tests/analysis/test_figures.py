"""analysis/figures.py: panels, lines and bands of what is drawn; legends that count the seeds;
the same figure whether drawn here or in a forked process."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
from matplotlib.ticker import MaxNLocator

from analysis import figures
from analysis.load import load_study
from analysis.report import build
from tests.analysis.public import digest, odd_study, public_run, sweep_parent


@pytest.mark.xdist_group("analysis")
def test_figures_structure(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    fig = figures.panels(study, "ext/return_mean")
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["Breakout", "Pong", "Seaquest"]
    by_title = {ax.get_title(): ax for ax in visible}
    assert len(by_title["Pong"].get_lines()) == 3  # rf, idf, random
    assert len(by_title["Pong"].collections) == 3  # one standard-error band each (2 seeds)
    assert {line.get_label().split(" ")[0] for line in by_title["Seaquest"].get_lines()} == {"extrinsic", "ext_int"}
    assert by_title["Pong"].get_xlabel() == "frames (millions)" and by_title["Pong"].get_ylabel() == "extrinsic return"
    assert by_title["Pong"].get_lines()[0].get_xdata().max() == pytest.approx(4 * 1000 / 1e6)  # frames in millions
    assert fig._suptitle.get_text().startswith("sweep: extrinsic return")  # config-<hash> reads as "sweep"
    pong_rf = next(line for line in by_title["Pong"].get_lines() if line.get_label().startswith("rf"))
    y = pong_rf.get_ydata()
    assert np.nanmax(y) == pytest.approx(3.0)  # mean of the two seeds' finals
    iqm = figures.iqm_curves(study, reps=50)
    assert len(iqm.axes) == 1 and len(iqm.axes[0].get_lines()) == 2  # rf and idf (games with a random baseline)


def test_figures_give_each_methods_seeds_and_write_where_the_count_changes(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    for seed in (0, 1):
        public_run(client, parent, "Pong", seed, [1.0, 2.0, 3.0])
        public_run(client, parent, "Breakout", seed, [1.0, 2.0, 3.0])
    public_run(client, parent, "Pong", 2, [2.0, 3.0], steps=[200, 300])  # starts later, ends at the budget
    public_run(client, parent, "Pong", 0, [4.0, 5.0], feat="idf", steps=[299, 300])  # on one grid point only
    fig = figures.panels(load_study(parent.info.run_id, store))
    assert sorted(t.get_text() for t in fig.legends[0].get_texts()) == ["idf (n=1)", "rf (n=2-3)"]
    axes = {ax.get_title(): ax for ax in fig.axes if ax.get_visible()}
    lines = {line.get_label(): line for line in axes["Pong"].get_lines()}
    assert lines["idf (n=1)"].get_marker() == "o" and lines["rf (n=3)"].get_marker() != "o"  # one point: a marker
    # rf starts on two seeds and the third joins at 800 frames; Breakout's two seeds span it all: nothing written.
    assert [t.get_text() for t in axes["Pong"].texts] == ["n=2", "n=3"] and not axes["Breakout"].texts


def test_titles_use_the_sweeps_names_not_their_hashes():
    from analysis.figures import display_name
    from analysis.load import Study

    def named(name):
        return display_name(Study(name, pd.DataFrame(), pd.DataFrame()))

    assert named("atari48-9c691f5ed7ae + fig2_mario-0123456789ab") == "atari48 + fig2_mario"
    assert named("config-50a1df546c1b") == "sweep" and named("curiosity") == "curiosity"


def styles_by_label(fig) -> dict[str, set]:
    found: dict[str, set] = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            method = line.get_label().rsplit(" (n=", 1)[0]
            found.setdefault(method, set()).add((line.get_color(), str(line.get_linestyle())))
    return found


def test_legends_count_the_runs_drawn_and_each_setting_keeps_one_style_on_every_panel(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"}, overrides="feat=rf,idf agent=curiosity,random")
    for game in ("Pong", "Breakout"):
        for seed in range(3):
            public_run(client, parent, game, seed, [1.0, 2.0, 3.0], run_key=f"{game}-rf-{seed}")
        public_run(client, parent, game, 0, [0.0, 0.0, 0.0], agent="random", feat="none", run_key=f"{game}-random")
        public_run(client, parent, game, 0, [1.0, 3.0, 4.0], feat="idf", config={"scale.num_envs": 4},
                   run_key=f"{game}-idf-4")  # fmt: skip
    public_run(client, parent, "Pong", 3, [5.0, 5.0, 5.0], metric="ext/length_mean", run_key="Pong-rf-3")  # no return
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 2.0], feat="idf", config={"scale.num_envs": 2}, run_key="P-idf-2")
    study = load_study(parent.info.run_id, store)
    fig = figures.panels(study)
    assert sorted(t.get_text() for t in fig.legends[0].get_texts()) == [
        "idf (scale.num_envs=2) (n=1)", "idf (scale.num_envs=4) (n=1)", "random (n=1)", "rf (n=3)"
    ]  # fmt: skip
    styles = styles_by_label(fig)
    assert all(len(s) == 1 for s in styles.values()), styles  # the same on every panel
    assert len({next(iter(s)) for s in styles.values()}) == len(styles)  # and no two alike
    legend = sorted(t.get_text() for t in figures.iqm_curves(study, reps=20).axes[0].get_legend().get_texts())
    assert legend == ["idf (scale.num_envs=2) (1 game, 1 run)", "idf (scale.num_envs=4) (2 games, 2 runs)",
                      "rf (2 games, 6 runs)"]  # fmt: skip


@pytest.mark.parametrize("games", [1, 4, 54])
def test_the_title_of_a_figure_of_any_size_clears_its_panels_titles(client, store, games):
    # Matplotlib's default title height is a share of the figure's: on 5 rows of panels and more it sank
    # into the first row's titles.
    parent = sweep_parent(client, params={"env.game": ",".join(f"G{i}" for i in range(games))}, overrides="feat=rf")
    for i in range(games):
        public_run(client, parent, f"G{i}", 0, [1.0, 2.0, 3.0], run_key=f"{i}-rf")
    fig = figures.panels(load_study(parent.info.run_id, store))
    fig.canvas.draw()  # where Matplotlib places each title
    renderer = fig.canvas.get_renderer()
    title = fig._suptitle.get_window_extent(renderer)
    assert fig.bbox.contains(title.x0, title.y0) and fig.bbox.contains(title.x1, title.y1)
    panels = [ax.title.get_window_extent(renderer) for ax in fig.axes if ax.get_visible()]
    assert len(panels) == games and not [p for p in panels if p.overlaps(title)]


def test_ticks_made_only_where_they_show_draw_the_same_figure(client, store, tmp_path, monkeypatch):
    study = load_study(odd_study(client, ["Pong", "Breakout", "Seaquest", "Qbert"]).info.run_id, store)
    figures.panels(study).savefig(tmp_path / "in_view.png", dpi=120)
    monkeypatch.setattr(figures, "_InView", MaxNLocator)  # a tick for every location the locator gives
    figures.panels(study).savefig(tmp_path / "every_tick.png", dpi=120)
    assert digest(tmp_path / "in_view.png") == digest(tmp_path / "every_tick.png")


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: nothing to fork for")
def test_figures_drawn_in_forked_processes_are_the_ones_drawn_in_this_one(client, store, tmp_path):
    parent = odd_study(client, ["Pong", "Breakout", "Seaquest"])
    study = load_study(parent.info.run_id, store)
    mine = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {0})  # one core: drawn here
        build(study, tmp_path / "serial", reps=20)
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))  # cores to spare: in forked processes
        build(study, tmp_path / "forked", reps=20)
    finally:
        os.sched_setaffinity(0, mine)
    serial, forked = (sorted(p.name for p in (tmp_path / d).iterdir()) for d in ("serial", "forked"))
    assert serial == forked and "returns.png" in serial and "iqm.png" in serial
    for name in serial:
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "forked" / name).read_bytes(), name
