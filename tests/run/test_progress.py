"""curiosity/run/progress.py: the closing line, and the progress bar on rank 0's terminal alone."""

from __future__ import annotations

from types import SimpleNamespace

from curiosity.config import Config
from curiosity.run.progress import finished_line, progress_bar


def test_the_finished_line_gives_the_last_return_and_the_best_and_the_runs_own_page():
    tracker = SimpleNamespace(uri="http://h:5000", experiment_id="3", run_id="abc")
    rows = [{"step": 1}, {"step": 2, "ext/return_mean": 1.5, "ext/return_best": 4.0},
            {"step": 3, "ext/return_mean": 2.25, "ext/return_best": 5.0}]  # fmt: skip
    state = SimpleNamespace(curve=rows, elapsed_s=3725.4)
    assert finished_line("Breakout-rf-s0", tracker, state) == (
        "finished Breakout-rf-s0 (run abc): final return 2.25, best 5.00, 1:02:05 of training; "
        "dashboard: http://h:5000/#/experiments/3/runs/abc"
    )
    state.curve = rows[:1]
    assert "(run abc): no episode finished, 1:02:05 of training" in finished_line("x", tracker, state)


def test_only_rank_0_draws_the_progress_bar():
    cfg = Config()
    assert progress_bar(cfg, 0, 10, leader=False).disable
    cfg.progress = False
    assert progress_bar(cfg, 0, 10, leader=True).disable  # and not off a terminal or when asked not to
