"""analysis/tables.py: every table number against a hand computation, compared only where methods
share grid points and budgets, and rendered as a real Markdown parser reads it."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import render, tables
from analysis.load import load_study
from analysis.report import build
from tests.analysis.public import public_run, sweep_parent


@pytest.mark.xdist_group("analysis")
def test_final_returns_table(study_store):
    uri, parent = study_store
    finals = tables.final_returns(load_study(parent.info.run_id, uri)).set_index(["env", "method"])
    assert finals.loc[("Pong", "rf"), "mean"] == pytest.approx(3.0)
    assert finals.loc[("Pong", "rf"), "se"] == pytest.approx(1.0)  # finals 4 and 2
    assert finals.loc[("Pong", "idf"), ["mean", "se"]].tolist() == pytest.approx([7.0, 1.0])
    assert finals.loc[("Breakout", "rf"), ["mean", "se"]].tolist() == pytest.approx([2.0, 1.0])
    assert finals.loc[("Breakout", "idf"), ["mean", "se"]].tolist() == pytest.approx([0.5, 0.5])
    assert finals.loc[("Pong", "random"), ["mean", "se"]].tolist() == pytest.approx([1.0, 0.0])
    assert finals.loc[("Seaquest", "ext_int"), ["mean", "se"]].tolist() == pytest.approx([30.5, 0.5])
    assert (finals.seeds == 2).all()


@pytest.mark.xdist_group("analysis")
def test_win_rates_against_random(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    wins = tables.win_rates(study).set_index("method")
    # Pong: rf (2..3) and idf (3..7) above random (1) throughout; Breakout: both below random (5) throughout.
    for method in ("rf", "idf"):
        assert wins.loc[method, ["games", "wins_most", "wins_end"]].tolist() == [2, 1, 1]
        assert wins.loc[method, "win_rate_most"] == 0.5 and wins.loc[method, "win_rate_end"] == 0.5
    detail = tables.compare(study, "rf", "random").set_index("env")
    assert detail.loc["Pong", "frac_above"] == 1.0 and detail.loc["Breakout", "frac_above"] == 0.0
    assert detail.loc["Pong", ["final_a", "final_b"]].tolist() == pytest.approx([3.0, 1.0])
    assert "extrinsic" not in wins.index  # no random agent on Seaquest


@pytest.mark.xdist_group("analysis")
def test_idf_vs_rf_head_to_head(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    h2h = tables.head_to_head(study, "idf", "rf").iloc[0]
    # Pong: idf (3..7) above rf (2..3) throughout; Breakout: idf (0..0.5) below rf (1..2) throughout.
    assert (h2h.games, h2h.wins_most, h2h.wins_end) == (2, 1, 1)
    # P(idf > rf): Pong finals idf {6, 8} vs rf {4, 2} -> 1; Breakout idf {1, 0} vs rf {1, 3} -> (0.5)/4
    assert tables.improvement(study, "idf", "rf") == pytest.approx((1.0 + 0.5 / 4) / 2)


@pytest.mark.xdist_group("analysis")
def test_extrinsic_vs_intrinsic_table(study_store):
    uri, parent = study_store
    ext = tables.extrinsic_vs_intrinsic(load_study(parent.info.run_id, uri)).set_index("method")
    assert ext.loc["extrinsic", ["mean", "se"]].tolist() == pytest.approx([15.0, 5.0])
    assert ext.loc["ext_int", ["mean", "se"]].tolist() == pytest.approx([30.5, 0.5])
    md = render.by_game_md(ext.reset_index(), {"extrinsic": "Ext only", "ext_int": "Ext + Int"})
    assert "| Ext only | 15.00 ± 5.00 |" in md and "| Ext + Int | 30.50 ± 0.50 |" in md


@pytest.mark.xdist_group("analysis")
def test_iqm_of_normalised_finals(study_store):
    uri, parent = study_store
    study = load_study(parent.info.run_id, uri)
    scores = tables.normalized_finals(study)
    # Pong: random 1, best mean 7 (idf) -> rf finals {4, 2} -> {0.5, 1/6}.
    assert sorted(scores["rf"]["Pong"]) == pytest.approx([1 / 6, 0.5])
    assert sorted(scores["idf"]["Pong"]) == pytest.approx([5 / 6, 7 / 6])
    # Breakout: random (5) is the best method, so there is no 0-to-1 scale; Seaquest has no random run.
    # Both are left out and said so, never mixed in as raw points.
    assert "Breakout" not in scores["rf"] and "Seaquest" not in scores.get("extrinsic", {})
    assert tables.normalisation_notes(study) == [
        "Breakout: no method beats the random agent, so no normalised score; left out of the IQM",
        "Seaquest: no random run, so no normalised score; left out of the IQM",
    ]
    agg = tables.aggregate(study, reps=200).set_index("method")
    assert agg.loc["rf", "games"] == 1 and agg.loc["rf", "iqm"] == pytest.approx(np.mean([1 / 6, 0.5]))
    assert agg.loc["rf", "ci_low"] <= agg.loc["rf", "iqm"] <= agg.loc["rf", "ci_high"]


def test_methods_that_share_no_grid_point_are_left_out_of_the_comparison_not_counted_as_a_loss(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    for env in ("Pong", "Breakout"):
        public_run(client, parent, env, 0, [5.0, 6.0, 7.0])
    public_run(client, parent, "Pong", 0, [1.0, 1.0, 1.0], agent="random", feat="none")
    # Breakout's random run starts after the rf run ends: no common frame, nothing to compare.
    public_run(client, parent, "Breakout", 0, [1.0, 1.0, 1.0], agent="random", feat="none", steps=[400, 500, 600])
    study = load_study(parent.info.run_id, store)
    wins = tables.win_rates(study).set_index("method")
    assert wins.loc["rf", "games"] == 1 and wins.loc["rf", "wins_most"] == 1 and wins.loc["rf", "wins_end"] == 1
    assert tables.comparison_notes(study, "rf", "random") == [
        "Breakout: rf and random share no point of the common frame grid; left out of rf vs random"
    ]
    assert tables.comparison_notes(study, "random", "rf") == [
        "Breakout: random and rf share no point of the common frame grid; left out of random vs rf"
    ]


def test_a_game_with_only_random_runs_is_never_mixed_into_normalised_scores(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout"})
    public_run(client, parent, "Pong", 0, [1.0, 1.0, 1.0], agent="random", feat="none")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 5.0])
    public_run(client, parent, "Breakout", 0, [40.0, 40.0, 40.0], agent="random", feat="none")
    study = load_study(parent.info.run_id, store)
    scores = tables.normalized_finals(study)
    assert {m: sorted(games) for m, games in scores.items()} == {"random": ["Pong"], "rf": ["Pong"]}
    assert scores["rf"]["Pong"].tolist() == [1.0] and scores["random"]["Pong"].tolist() == [0.0]
    assert "Breakout: no method beats the random agent, so no normalised score; left out of the IQM" in (
        tables.normalisation_notes(study)
    )
    assert tables.aggregate(study, reps=50).set_index("method").loc["rf", "iqm"] == pytest.approx(1.0)


def test_methods_with_different_budgets_are_compared_at_the_shorter_one(client, store, tmp_path):

    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf,idf seed=0 agent=curiosity,random")
    steps = [10_000, 20_000, 30_000, 40_000]  # rf and idf: 160 k frames; random: 80 k
    rf = public_run(client, parent, "Pong", 0, [50.0, 90.0, 110.0, 130.0], steps=steps, budget=40_000)
    public_run(client, parent, "Pong", 0, [40.0, 95.0, 120.0, 150.0], feat="idf", steps=steps[:2] + [25_000, 30_000],
               budget=30_000)  # fmt: skip
    public_run(client, parent, "Pong", 0, [100.0, 100.0], agent="random", feat="none", steps=steps[:2], budget=20_000)
    study = load_study(parent.info.run_id, store)
    # rf's end (130 at 160 k frames) against random's (100 at 80 k) would be a win; at 80 k it has 90: a loss.
    detail = tables.compare(study, "rf", tables.RANDOM).set_index("env")
    assert (detail.loc["Pong", "final_a"], detail.loc["Pong", "final_b"], detail.loc["Pong", "frames"]) == (
        90.0, 100.0, 80_000
    )  # fmt: skip
    wins = tables.win_rates(study).set_index("method")
    assert (wins.loc["rf", "games"], wins.loc["rf", "wins_end"]) == (1, 0)
    assert tables.normalized_finals(study) == {}  # at 80 k frames random (100) is the best: no 0-to-1 scale
    assert tables.normalisation_notes(study) == [
        "Pong: no method beats the random agent, so no normalised score; left out of the IQM"
    ]
    # idf (to 120 k frames) against rf (to 160 k): both at 120 k, where idf has 150 and rf 110.
    h2h = tables.compare(study, "idf", "rf").set_index("env").loc["Pong"]
    assert (h2h.final_a, h2h.final_b, h2h.frames) == (150.0, 110.0, 120_000)
    assert tables.improvement(study, "idf", "rf") == 1.0
    assert tables.final_returns(study).set_index("method").loc["rf", "mean"] == 130.0  # its own end, not compared
    assert rf in set(study.runs.run_id)
    assert (
        "Pong: budgets differ between methods (idf: 30000, random: 20000, rf: 40000 agent steps): every "
        "comparison takes each method at the shortest, 80,000 frames" in study.issues
    )
    build(study, tmp_path / "out", reps=20)
    page = (tmp_path / "out" / "report.md").read_text()
    assert page.count(tables.EQUAL_FRAMES) == 3  # above the win rates, the IQM and IDF vs RF
