"""What the analysis shows and touches: Markdown tables as a real parser renders them (any game name,
any number of games), figures whose legends and line styles say what is drawn, and stores that are
opened to be read and never written, written straight through MLflow's public client."""

import hashlib
import os
import socket
import sqlite3
import time
from pathlib import Path

import pytest
from markdown_it import MarkdownIt
from matplotlib.ticker import MaxNLocator
from mlflow import MlflowClient

from analysis import figures
from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from analysis.report import build
from tests.test_analysis_messy import public_run, sweep_parent

# Names that would break a table or turn into markup if written as they are.
ODD_GAMES = ["Pong|2", "A*B_c*", "<b>x</b>", "$5 [x](y)", "back\\slash", "`tick`", "~~gone~~", "a&amp;b"]
MARKDOWN = MarkdownIt("commonmark").enable("table")


@pytest.fixture
def client(store):
    return MlflowClient(store)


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


def test_every_table_renders_each_name_as_spelled_and_many_games_as_rows(client, store, tmp_path):
    games = [*ODD_GAMES, "G9", "G10", "G11", "G12"]
    parent = odd_study(client, games)
    build(load_study(parent.info.run_id, store), tmp_path / "out", reps=20)
    out = tmp_path / "out"
    [finals] = rendered_tables((out / "final_returns.md").read_text())
    assert finals[0] == ["game", "idf", "random", "rf"]
    assert sorted(row[0] for row in finals[1:]) == sorted(games) and {len(row) for row in finals} == {4}
    assert dict((row[0], row[3]) for row in finals[1:])["Pong|2"] == "3.00"
    page = (out / "report.md").read_text()
    for table in rendered_tables(page):
        assert len({len(row) for row in table}) == 1, table  # no cell split by a name's `|`
    rows = [line for name in ("final_returns", "win_rates", "iqm", "idf_vs_rf")
            for line in (out / f"{name}.md").read_text().splitlines() if line.startswith("|")]  # fmt: skip
    assert max(map(len, rows)) < 100  # a row per game: no line grows with the number of games
    assert MARKDOWN.parse(page)[1].content == parent.data.tags["sweep"]


def test_a_few_games_are_columns_and_their_names_render_as_spelled(client, store, tmp_path):
    parent = odd_study(client, ODD_GAMES[:3])
    build(load_study(parent.info.run_id, store), tmp_path / "out", reps=20)
    [finals] = rendered_tables((tmp_path / "out" / "final_returns.md").read_text())
    assert finals[0] == ["method", *sorted(ODD_GAMES[:3])]
    assert [row[0] for row in finals[1:]] == ["idf", "random", "rf"]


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


def digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def written(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


def foreign_database(path: Path) -> Path:
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE notes (text)")
    return path


CASES = {
    "missing": (lambda d: d / "typo" / "mlflow.db", "sqlite:///{}", "the file does not exist"),
    "empty": (lambda d: written(d / "e.db", b""), "sqlite:///{}", "the file is empty"),
    "text": (lambda d: written(d / "t.db", b"a\n"), "sqlite:///{}", "is not a SQLite database"),
    "foreign": (lambda d: foreign_database(d / "f.db"), "sqlite:///{}", "has no MLflow tables"),
    "plain path": (lambda d: d / "e.db", "{}", "is not a tracking URI: give sqlite:///"),
    "bad scheme": (lambda d: d / "e.db", "sqlte:///{}", "schemes read: sqlite, postgresql"),
    "no folder": (lambda d: d / "mlruns", "file://{}", "is not an mlruns folder"),
}


@pytest.mark.parametrize("case", CASES)
def test_a_store_that_is_not_one_gets_one_line_and_is_left_untouched(case, store, tmp_path, capsys):
    make, uri, says = CASES[case]
    (tmp_path / "e.db").write_bytes(b"")
    path = make(tmp_path)
    before = digest(path)
    with pytest.raises(SystemExit) as stop:
        analysis_main(["grid", "--out", str(tmp_path / "out"), "--tracking-uri", uri.format(path), "--no-log"])
    assert says in str(stop.value) and "\n" not in str(stop.value), stop.value
    assert stop.value.code != 0 and digest(path) == before and not (tmp_path / "typo").exists()
    assert "Traceback" not in capsys.readouterr().err


def test_reading_a_store_leaves_it_byte_for_byte_and_a_quote_in_a_name_is_found(client, store, tmp_path):
    parent = sweep_parent(client, name="it's", params={"env.game": "Pong"})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    path = Path(store.removeprefix("sqlite:///"))
    before = digest(path)
    study = load_study("it's", store)
    assert study.name == "it's" and len(study.runs) == 1
    assert analysis_main(["it's", "--out", str(tmp_path / "out"), "--no-log", "--cache", str(tmp_path / "c")]) == 0
    assert digest(path) == before
    with pytest.raises(SystemExit, match="both ' and \""):
        load_study('it\'s "quoted"', store)
    with pytest.raises(SystemExit, match="^MLflow: Invalid clause") as stop:
        analysis_main(["it's", "--out", str(tmp_path / "out"), "--no-log", "--filter", "tags.seed ==="])
    assert "\n" not in str(stop.value) and digest(path) == before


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


def test_the_status_of_a_sweep_names_each_cells_state_and_the_time_left(client, store, capsys):
    games = ["Pong", "Breakout", "Seaquest", "Venture", "Qbert", "Alien"]
    parent = sweep_parent(client, name="live", params={"env.game": ",".join(games)})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    training = public_run(client, parent, "Breakout", 0, [50.0, 50.0], steps=[100, 200], status="RUNNING",
                          metric="perf/sps")  # fmt: skip  # its trainer: this process, alive
    client.set_tag(training, "lease", f"{socket.gethostname()}:{os.getpid()}:abcd1234")
    stopped = public_run(client, parent, "Seaquest", 0, [1.0], steps=[100], status="KILLED")
    client.set_tag(stopped, "stop_reason", "Preempted: SIGTERM")
    failed = public_run(client, parent, "Venture", 0, [1.0], steps=[100], status="FAILED")
    client.set_tag(failed, "error", "Diverged: ppo/loss is nan at update 3")
    gone = public_run(client, parent, "Alien", 0, [1.0], steps=[100], status="RUNNING")
    client.set_tag(gone, "lease", "node-7:4242:abcd1234")
    client.set_tag(gone, "lease_expires", f"{time.time() - 3600:.3f}")
    before = digest(Path(store.removeprefix("sqlite:///")))
    assert analysis_main(["live", "--status"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:7] == ["live: 6 cells", *(f"  {state:<12} 1" for state in
                         ("finished", "training", "stopped", "stale", "failed", "not started"))]  # fmt: skip
    # 100 steps left of Breakout's 300, and Qbert's 300 not started, at the 50 steps/s Breakout measures: 8 s.
    assert lines[7] == ("about 1 min left at the training jobs' measured 50 agent steps/s (1 job; stopped, stale "
                        "and failed cells not counted)")  # fmt: skip
    assert "  stopped: env.game=Seaquest: Seaquest-rf-s0: Preempted: SIGTERM; re-launch the sweep to resume it" in lines
    assert "  failed: env.game=Venture: Venture-rf-s0: Diverged: ppo/loss is nan at update 3" in lines
    assert any(line.startswith("  stale: env.game=Alien: Alien-rf-s0: lease expired ") for line in lines)
    assert "  env.game=Breakout: Breakout-rf-s0, step 200 of 300, 50 agent steps/s" in lines
    assert digest(Path(store.removeprefix("sqlite:///"))) == before  # the status view writes nothing
    with pytest.raises(SystemExit, match="is an experiment, not a sweep"):
        analysis_main(["curiosity", "--status"])
