"""curiosity/run/saver.py: where a checkpoint goes when the store or the disk fails: a full disk,
a short tracking outage ridden out, a long one saved to local disk and resumed from, a SQLite file
whose write lock other writers hold."""

from __future__ import annotations

import re
import subprocess
import sys
from types import SimpleNamespace

import pytest
import torch

from curiosity.run.saver import Saver
from curiosity.run.tracker import Tracker
from curiosity.schema import (
    CHECKPOINT_TAG,
    STOP_REASON_TAG,
)
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, cli, copy_of_new_store
from tests.run.faults import checkpointed_run, log_of, only_run, small_disk, steps_of, update_of
from tests.servers import wait_for

pytestmark = pytest.mark.slow


def test_a_full_disk_stops_in_one_line_with_the_last_checkpoint_kept_and_resumes_once_there_is_space(
    tmp_path, new_store_file, monkeypatch
):
    # 100 MB holds the store and one smoke checkpoint (65 MB), not two: the save of update 2 fails.
    with small_disk(tmp_path / "disk", "100M") as disk:
        uri = copy_of_new_store(new_store_file, disk)
        monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
        args = ["scale=smoke", *PLUMBING, "scale.total_steps=384", "progress=false"]
        out = cli(args, cwd=disk)
        text = out.stdout + out.stderr
        assert out.returncode == 74, text[-3000:]
        assert "Traceback" not in text and "Error executing job" not in text
        assert (
            out.stdout.strip()
            .splitlines()[-1]
            .endswith(  # the log's last line (Hydra logs to stdout)
                "disk full: could not save the checkpoint of update 2 ([Errno 28] No space left on device); the "
                "checkpoint of update 1 is kept: free space and run the same command again, it resumes from there"
            )
        ), text[-2000:]
        client, run = only_run(uri)
        assert run.info.status == "KILLED" and run.data.tags[STOP_REASON_TAG].startswith("disk full: ")

        subprocess.run(["mount", "-o", "remount,size=400M", str(disk)], check=True)  # space again
        again = cli(args, cwd=disk)
        assert again.returncode == 0, again.stderr[-3000:]
        assert "resumed from update 1" in again.stdout
        client, run = only_run(uri)
        assert run.info.status == "FINISHED" and STOP_REASON_TAG not in run.data.tags
        assert [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")] == [128, 256, 384]


def test_a_short_tracking_outage_is_ridden_out_and_the_buffered_metrics_keep_their_steps(tmp_path, outage):
    server, args, spool = outage
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    # The server is down: training goes on past several updates, checkpointing locally.
    wait_for(lambda: "tracking store is unreachable" in log_of(tmp_path), 120, "the outage warning")
    # An update's line follows its checkpoint's upload, which may be the request the outage cut.
    wait_for(lambda: re.search(r"update \d+ ", log_of(tmp_path)), 120, "an update's line")
    down_at = max(int(u) for u in re.findall(r"update (\d+) ", log_of(tmp_path)))
    wait_for(lambda: proc.poll() is not None or f"update {down_at + 3} " in log_of(tmp_path), 120, "training on")
    assert proc.poll() is None  # still running: an outage shorter than tracking.outage_minutes does not stop it
    assert list(spool.glob("*.pt"))
    with server() as uri:
        assert proc.wait(timeout=300) == 0, log_of(tmp_path)[-3000:]
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]  # each step once, in order
        assert "the tracking store is back" in log_of(tmp_path)
        assert not list(spool.glob("*.pt"))  # the local checkpoint is gone once the store has a newer one


def test_a_long_outage_stops_with_a_local_checkpoint_and_the_rerun_resumes_from_it(tmp_path, outage):
    server, args, spool = outage
    args = [*args, "tracking.outage_minutes=0.05"]  # 3 s
    with server() as uri:
        proc = cli(args, cwd=tmp_path, background=True)
        wait_for(lambda: checkpointed_run(uri), 240, "the first checkpoint")
    assert proc.wait(timeout=120) == 75, log_of(tmp_path)[-3000:]  # EX_TEMPFAIL: try again later
    assert re.search(r"unreachable for 0.05 min .*checkpointed in .*spool", log_of(tmp_path))
    [local] = spool.glob("*.pt")
    held = torch.load(local, weights_only=True)["update"]
    with server() as uri:
        stored = update_of(checkpointed_run(uri).data.tags[CHECKPOINT_TAG])
        assert held > stored  # the updates trained during the outage are not lost
        out = cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-3000:]
        assert f"resuming from the local checkpoint {local} (update {held})" in out.stdout + out.stderr
        client, run = only_run(uri)
        assert run.info.status == "FINISHED"
        assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 17)]
        assert not local.exists()


def test_a_sqlite_file_locked_past_mlflows_wait_is_ridden_out_as_an_outage(store, tmp_path, compose_cfg):
    # Many local writers on one file: one of them holds the write lock longer than MLflow waits for it
    # (20 s); reads still get through, so the store answers, and the save must not count it a real error.
    cfg = validate(compose_cfg(["scale=smoke", "checkpoint_minutes=0", f"tracking.spool_dir={tmp_path / 'spool'}"]))
    curve: list[dict] = []  # the Saver takes rows already in the curve as logged (a resumed run's)
    state = SimpleNamespace(update=1, curve=curve, snapshot=lambda: {"update": state.update, "curve": list(curve)})
    lock = "import sqlite3, sys, time\nc = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
    lock += "c.execute('BEGIN IMMEDIATE')\nprint('locked', flush=True)\ntime.sleep(25)\n"
    with Tracker.open(cfg.tracking, "b" * 16, "locked", {}) as tracker:
        saver = Saver(tracker, state, cfg)  # type: ignore[arg-type]  # what a TrainingState gives it
        curve.append({"update": 1, "step": 128, "frames": 512, "time_s": 1.0, "perf/sps": 100.0})
        db = store.removeprefix("sqlite:///")
        holder = subprocess.Popen([sys.executable, "-c", lock, db], stdout=subprocess.PIPE, text=True)
        assert holder.stdout.readline() == "locked\n"
        saver.completed(final=False)  # waits MLflow's 20 s for the lock, then holds the checkpoint locally
        assert saver.outage_since is not None and saver.spool.path.exists()
        holder.wait(timeout=30)
        curve.append({"update": 2, "step": 256, "frames": 1024, "time_s": 2.0, "perf/sps": 100.0})
        state.update = 2
        saver.completed(final=True)  # the lock is free: both updates' rows and the checkpoint go up
        assert saver.outage_since is None and not saver.spool.path.exists()
        assert steps_of(tracker.client, tracker.run_id) == [128, 256]
        assert update_of(tracker.client.get_run(tracker.run_id).data.tags[CHECKPOINT_TAG]) == 2
