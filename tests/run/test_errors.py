"""curiosity/run/errors.py: what stops a run, each injected for real: a NaN reward, a crashed env,
SIGTERM and SIGINT (StopSignals), each ending in one line, the last good checkpoint kept."""

from __future__ import annotations

import glob
import os
import re
import signal
import time
from pathlib import Path

import pytest
import torch

from curiosity.run.errors import Diverged, Preempted, StopSignals
from curiosity.run.trainer import train
from curiosity.schema import (
    CHECKPOINT_TAG,
    ERROR_TAG,
    LEASE_EXPIRES_TAG,
    LEASE_TAG,
    STOP_REASON_TAG,
)
from tests.conftest import PLUMBING, cli
from tests.run.faults import artifact_file, crashed_run, only_run, steps_of, update_of

pytestmark = pytest.mark.slow


def test_a_nan_reward_stops_the_run_failed_at_that_update_with_the_last_good_checkpoint(faulty, store):
    # 4 envs x 32 steps an update (PLUMBING): the reward turns NaN on each env's 73rd step, inside update 3.
    cfg = faulty(
        ["agent=ext_int", *PLUMBING, "scale.total_steps=768", "scale.obs_norm_steps=30", "checkpoint_minutes=60"],
        nan_after=72,
    )
    with pytest.raises(Diverged, match=r"diverged at update 3: int/reward_mean=nan|diverged at update 3: .*loss/"):
        train(cfg)
    client, run = only_run(store)
    assert run.info.status == "FAILED"
    assert "diverged at update 3" in run.data.tags[ERROR_TAG] and "nan" in run.data.tags[ERROR_TAG]
    # The only checkpoint is the one saved on the way out: update 2, the last good one.
    assert update_of(run.data.tags[CHECKPOINT_TAG]) == 2
    assert steps_of(client, run.info.run_id) == [128, 256]
    state = torch.load(artifact_file(run, run.data.tags[CHECKPOINT_TAG]), weights_only=True)
    assert all(torch.isfinite(v).all() for v in state["agent"].values() if v.is_floating_point())


def test_a_crash_saves_the_last_update_and_a_later_finish_clears_the_error(faulty, store, tmp_path):
    cfg, switch = crashed_run(faulty, tmp_path, checkpoint_minutes=60)
    client, run = only_run(store)
    assert run.info.status == "FAILED" and "injected env crash" in run.data.tags[ERROR_TAG]
    assert update_of(run.data.tags[CHECKPOINT_TAG]) == 2  # saved on the way out, not by the 60-minute timer
    switch.unlink()
    assert train(cfg) == "finished"
    client, after = only_run(store)
    assert after.info.run_id == run.info.run_id and after.info.status == "FINISHED"
    assert ERROR_TAG not in after.data.tags and STOP_REASON_TAG not in after.data.tags
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 6)]


@pytest.mark.parametrize("signum,stop", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Preempted)])
def test_a_signal_whose_exception_a_finaliser_swallowed_still_stops_the_loop(signum, stop):
    # Python raises a signal's exception wherever the main thread is; inside a finaliser it is printed
    # as "Exception ignored" and lost, and the run trained on to its end and exited 0 (seen twice under
    # load before this check). The loop asks StopSignals.check() after every update.
    class Finaliser:
        def __del__(self):
            os.kill(os.getpid(), signum)
            for _ in range(10_000):  # the handler runs here, between bytecodes: its exception is lost
                pass

    with StopSignals() as signals:
        Finaliser()  # collected at once: its __del__ runs
        with pytest.raises(stop):
            signals.check()
    assert signal.getsignal(signum) in (signal.default_int_handler, signal.SIG_DFL)  # restored


@pytest.mark.parametrize("signum,code,reason", [(signal.SIGTERM, 143, "SIGTERM: preempted"),
                                                (signal.SIGINT, 130, "SIGINT (Ctrl-C): interrupted")])  # fmt: skip
def test_a_signal_checkpoints_within_seconds_and_the_rerun_resumes(tmp_path, store, signum, code, reason):
    # No timed checkpoint within the test: the only one is what the signal makes the run write.
    # 24 updates, so that the run is still training when the test (one of several processes on its
    # worker's core) sees update 3; env workers, which get the signal too, as with a scheduler
    args = [
        "scale=smoke",
        *PLUMBING,
        "scale.total_steps=3072",
        "checkpoint_minutes=60",
        "progress=false",
        "env_workers=2",
    ]
    proc = cli(args, cwd=tmp_path, background=True)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        logs = glob.glob(str(tmp_path / "outputs" / "*" / "run.log"))
        if logs and re.search(r"update 3 ", Path(logs[0]).read_text()):
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before the signal could be sent"
    os.killpg(proc.pid, signum)  # as a scheduler or a terminal does: the whole process group
    sent = time.time()
    assert proc.wait(timeout=60) == code
    assert time.time() - sent < 20
    client, run = only_run(store)
    assert run.info.status == "KILLED" and run.data.tags[STOP_REASON_TAG].startswith(reason)
    # The last line says it in the tag's own words (not an empty "[ERROR] - " for Ctrl-C).
    last = Path(logs[0]).read_text().strip().splitlines()[-1]
    assert last.endswith(f"[ERROR] - {run.data.tags[STOP_REASON_TAG]}"), last
    saved = update_of(run.data.tags[CHECKPOINT_TAG])
    assert 3 <= saved < 24
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, saved + 1)]  # the buffered metrics too
    assert not {LEASE_TAG, LEASE_EXPIRES_TAG} & set(run.data.tags)  # released: a requeued job need not wait

    out = cli(args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resumed from update {saved}" in out.stdout + out.stderr
    client, after = only_run(store)
    assert after.info.status == "FINISHED" and STOP_REASON_TAG not in after.data.tags
    assert steps_of(client, run.info.run_id) == [128 * k for k in range(1, 25)]


def test_a_requeue_whose_scontrol_the_requeue_itself_stopped_still_exits_as_submitit_would():
    import subprocess

    import run

    def stopped_by_slurm(signum, frame):  # what submitit's handler meets when SLURM takes the job back first
        subprocess.check_call(["sh", "-c", "kill -TERM $$"])

    with pytest.raises(SystemExit) as exited:
        run.requeue(stopped_by_slurm)
    assert exited.value.code == -1

    def refused(signum, frame):  # scontrol said no: that is not a requeue
        subprocess.check_call(["sh", "-c", "exit 1"])

    with pytest.raises(subprocess.CalledProcessError):
        run.requeue(refused)
