"""analysis/paper.py: the paper's published numbers, shown beside ours."""

from __future__ import annotations

from analysis.load import load_study
from tests.analysis.public import public_run, sweep_parent


def test_the_sparse_reward_table_shows_the_papers_numbers_beside_ours(client, store, tmp_path):
    from analysis.report import build

    parent = sweep_parent(client, params={"env.game": "Venture"})
    public_run(client, parent, "Venture", 0, [0.0, 0.0, 0.0], agent="extrinsic")
    public_run(client, parent, "Venture", 0, [0.0, 100.0, 200.0], agent="ext_int")
    build(load_study(parent.info.run_id, store), tmp_path / "out", reps=20)
    page = (tmp_path / "out" / "report.md").read_text()
    assert "The paper (100 million frames, 3 seeds) beside ours (1 game, 1,200 frames per run)" in page
    assert "| Ext only (paper) | 0.00 ± 0.00 |" in page and "| Ext + Int (paper) | 416.00 ± 416.00 |" in page
