"""What a run says while it trains and when it ends: a progress bar on a terminal (a line per update
elsewhere), and its closing line."""

from __future__ import annotations

import datetime
import logging
import sys
from typing import TYPE_CHECKING

from tqdm import tqdm

from curiosity.config import Config
from curiosity.schema import EXT_RETURN_BEST, EXT_RETURN_MEAN, INT_REWARD_MEAN, PERF_SPS, dashboard

if TYPE_CHECKING:
    from curiosity.run.state import TrainingState
    from curiosity.run.tracker import Tracker

log = logging.getLogger(__name__)


def finished_line(name: str, tracker: Tracker, state: TrainingState) -> str:
    """The run's last line: what was trained, how well, for how long, and where to see it."""
    scored = [row for row in state.curve if EXT_RETURN_MEAN in row]
    score = (f"final return {scored[-1][EXT_RETURN_MEAN]:.2f}, best {scored[-1][EXT_RETURN_BEST]:.2f}"
             if scored else "no episode finished")  # fmt: skip
    took = datetime.timedelta(seconds=round(state.elapsed_s))
    page = dashboard(tracker.uri, tracker.experiment_id, tracker.run_id)
    return f"finished {name} (run {tracker.run_id}): {score}, {took} of training; dashboard: {page}"


def progress_bar(cfg: Config, initial: int, total: int, leader: bool) -> tqdm:
    """On rank 0's terminal only: the other ranks of a run train in step with it."""
    disable = not (leader and cfg.progress and sys.stderr.isatty())
    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True, disable=disable)


def report(bar: tqdm, row: dict, batch: int) -> None:
    ret = row.get(EXT_RETURN_MEAN, float("nan"))
    int_rew = row.get(INT_REWARD_MEAN, float("nan"))
    if bar.disable:
        log.info("update %d  steps %d  sps %.0f  ext return %.2f  int reward %.4g",
                 row["update"], row["step"], row[PERF_SPS], ret, int_rew)  # fmt: skip
    else:
        bar.set_postfix(sps=f"{row[PERF_SPS]:.0f}", ext_ret=f"{ret:.2f}", int_rew=f"{int_rew:.3g}")
        bar.update(batch)
