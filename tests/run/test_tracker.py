"""curiosity/run/tracker.py: what the run's MLflow record holds, NaN included."""

from __future__ import annotations

import pytest

from tests.run.faults import only_run

pytestmark = pytest.mark.slow


def test_nan_metrics_are_logged_as_nan(tmp_path, store):
    from curiosity.config import TrackingConfig
    from curiosity.run.tracker import Tracker

    with Tracker.open(TrackingConfig(), "k" * 16, "nan", {}) as tracker:
        tracker.log_rows([{"step": 1, "ppo/explained_variance": float("nan"), "perf/sps": 1.0}])
        tracker.finish()
    client, run = only_run(store)
    [metric] = client.get_metric_history(run.info.run_id, "ppo/explained_variance")
    assert metric.step == 1 and metric.value != metric.value  # NaN
