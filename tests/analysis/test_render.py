"""analysis/render.py: every table as a real Markdown parser renders it, any game name as spelled, a
few games as columns and many as rows."""

from __future__ import annotations

from analysis.load import load_study
from analysis.report import build
from tests.analysis.public import MARKDOWN, ODD_GAMES, odd_study, rendered_tables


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
