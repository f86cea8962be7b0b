"""benchmarks/store_load.py: runs' lifecycles through the project's client code, read back whole: 8 local
jobs on one SQLite file, 32 runs on an mlflow server on PostgreSQL, and 16 whose database restarts
(their checkpoints written to the artifact store directly)."""

from __future__ import annotations

import io
import sys

import pytest
import torch

from tests.benchmarks.scripts import load_script

pytestmark = pytest.mark.slow

SMALL = ["--updates", "4", "--update-s", "1", "--checkpoint-minutes", "0", "--checkpoint-mb", "2", "--no-record"]


@pytest.fixture
def load(monkeypatch):
    script = load_script("store_load", monkeypatch)
    monkeypatch.setitem(sys.modules, "store_load", script)  # its spawned processes are handed `worker` by name
    return script


def nothing_lost(result: dict, runs: int, updates: int, metrics: int) -> None:
    assert (result["runs"], result["finished"], result["checkpointed"]) == (runs, runs, runs), result
    assert result["rows_logged"] == result["rows_stored"] == runs * updates * metrics
    assert result["missing"] == result["duplicated"] == result["lease_lost"] == 0
    assert result["failed_n"] == 0, result["failed"]


def test_eight_local_jobs_on_one_sqlite_file_lose_nothing_and_every_call_is_timed(load, capsys):
    result = load.main(["--store", "sqlite", "--runs", "8", *SMALL])
    nothing_lost(result, 8, 4, len(load.METRICS))
    calls = result["calls"]
    assert calls["log_artifact"]["n"] == 8 * 4 * 2  # each update: its checkpoint and the curve
    assert calls["log_batch metrics"]["errors"] == 0 and calls["create_run"]["n"] == 8
    assert capsys.readouterr().out.rstrip().endswith("held: yes")


def test_thirty_two_runs_on_a_server_on_postgresql_lose_nothing_and_keep_their_leases(load, capsys):
    result = load.main(["--store", "server", "--runs", "32", "--procs", "2", *SMALL])  # the default lease, 120 s
    nothing_lost(result, 32, 4, len(load.METRICS))
    assert result["outages"] == 0 and result["calls"]["log_artifact"]["n"] == 32 * 4 * 2
    assert 0 < result["server_cpu"] <= 1 and 0 <= result["db_cpu"] <= 1  # the server's processes were found
    assert capsys.readouterr().out.rstrip().endswith("held: yes")


def test_sixteen_runs_ride_out_their_servers_database_restarting(load, capsys):
    # The database killed as a crash does and back 4 s later: the server answers TEMPORARILY_UNAVAILABLE
    # meanwhile, and each run holds its rows and checkpoint until it is back (saver.py, store.busy).
    # Their checkpoints go to the artifact store directly, not through the server: the other deployment.
    args = ["--store", "server", "--runs", "16", "--procs", "2", "--updates", "10", "--update-s", "1",
            "--checkpoint-minutes", "0.05", "--checkpoint-mb", "2", "--artifacts", "direct",
            "--fault", "database", "--fault-at", "8", "--fault-s", "4", "--no-record"]  # fmt: skip
    result = load.main(args)
    nothing_lost(result, 16, 10, len(load.METRICS))
    assert result["outages"] >= 1  # the restart was felt: some run held its writes locally meanwhile
    out = capsys.readouterr().out
    assert "checkpoints written to the artifact store directly" in out
    assert "fault: the database killed 8 s in, back 4 s later" in out and out.rstrip().endswith("held: yes")


def test_the_checkpoints_are_the_real_agents_size(load):
    template = load.checkpoint_template()
    buffer = io.BytesIO()
    torch.save(template, buffer)
    assert buffer.tell() > 10e6  # the agent's weights and Adam's two moments, not a stand-in
    assert template["optimizer"]["state"], "Adam's moments exist from the first step on"
