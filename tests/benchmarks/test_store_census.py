"""benchmarks/store_census.py: the rows a store holds are counted in its database, a lost or doubled
row shows, and the CPU a process group used is read from /proc."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from mlflow import MlflowClient
from mlflow.entities import Metric

from tests.benchmarks.scripts import load_script


def test_a_missing_row_a_doubled_row_and_a_run_never_created_are_counted(tmp_path, monkeypatch):
    census = load_script("store_census", monkeypatch)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    experiment = client.create_experiment("load")
    whole, gappy = (client.create_run(experiment).info.run_id for _ in range(2))
    rows = [Metric(key, 0.5, 1000, 128 * u) for key in ("a", "b") for u in (1, 2, 3)]
    client.log_batch(whole, metrics=rows)
    client.log_batch(gappy, metrics=[*rows[:-1], Metric("a", 0.25, 2000, 128)])  # b at step 384 lost, a at 128 twice
    client.set_tag(whole, "checkpoint", "checkpoints/checkpoint-0000003.pt")
    client.set_terminated(whole, "FINISHED")
    found = census.read_back(uri, ["a", "b"], updates=3, runs=3)  # the third run was never created
    assert found == {"runs": 2, "finished": 1, "checkpointed": 1, "rows_logged": 18, "rows_stored": 11,
                     "missing": 1 + 6, "duplicated": 1}  # fmt: skip
    result = {**found, "lease_lost": 0, "outages": 0}
    assert not census.held_up(result)
    assert census.held_up({**result, "finished": 3, "runs": 3, "missing": 0, "duplicated": 0})


def test_the_cpu_a_process_group_used_is_its_share_of_the_machine(monkeypatch):
    census = load_script("store_census", monkeypatch)
    cores = len(os.sched_getaffinity(0))
    busy = subprocess.Popen([sys.executable, "-c", "import time\nend = time.time() + 3\nwhile time.time() < end: pass"],
                            start_new_session=True)  # fmt: skip
    idle = subprocess.Popen(["sleep", "3"], start_new_session=True)
    try:
        shares = [census.CpuShare(lambda pgid=p.pid: census.processes(pgid, None)) for p in (busy, idle)]
        time.sleep(2.5)
        busy_share, idle_share = (s.share() for s in shares)
    finally:
        busy.kill(), idle.kill(), busy.wait(), idle.wait()
    assert 0.5 / cores < busy_share <= 1.05 / cores  # one core spinning, sampled every second
    assert idle_share < 0.05 / cores


def test_percentiles_are_of_the_sorted_values(monkeypatch):
    census = load_script("store_census", monkeypatch)
    values = [float(v) for v in range(100, 0, -1)]
    assert (census.percentile(values, 0.5), census.percentile(values, 0.99), census.percentile([], 0.5) != 0) == (
        51.0, 100.0, True)  # fmt: skip
