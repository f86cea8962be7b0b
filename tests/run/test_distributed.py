"""curiosity/run/distributed.py, end to end on 2 gloo ranks through run.py: one run (its world size in its
params, each step logged once), preempted by SIGTERM and resumed, a rank SIGKILLed (the other exits at
once, the run KILLED and resumable), a resume on another world size refused, and torchrun training the
same run as `distributed.procs=2`."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from mlflow import MlflowClient

from curiosity.algo.world import SOLO
from curiosity.config import Config
from curiosity.run.distributed import failure, join, leader_does, portable
from curiosity.schema import CHECKPOINT_TAG, RUN_KEY_TAG, STOP_REASON_TAG, run_key
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, ROOT, cli, compose_config
from tests.run.faults import only_run, steps_of, update_of

UPDATES = 8
ARGS = ["scale=smoke", *PLUMBING, f"scale.total_steps={128 * UPDATES}", "scale.obs_norm_steps=64",
        "checkpoint_minutes=0", "progress=false", "distributed.procs=2"]  # fmt: skip
RANK_EXITS_WITHIN_S = 30  # after its peer's death; it notices at its next collective (a closed socket)


def ranks_of(launcher: int) -> dict[int, int]:
    """{rank: pid} of the processes that `launcher` started as ranks (each names itself curiosity:r<rank>)."""
    found = {}
    for proc in Path("/proc").iterdir():
        try:
            stat = (proc / "stat").read_text() if proc.name.isdigit() else ""
        except OSError:
            continue
        comm, _, rest = stat.partition("(")[2].rpartition(")")
        if rest and int(rest.split()[1]) == launcher and comm.startswith("curiosity:r"):
            found[int(comm.removeprefix("curiosity:r"))] = int(proc.name)
    return found


def wait_for_checkpoint(client: MlflowClient, proc, at_least: int, timeout: float = 240) -> int:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        exp = client.get_experiment_by_name("curiosity")
        runs = client.search_runs([exp.experiment_id]) if exp else []
        tag = runs[0].data.tags.get(CHECKPOINT_TAG, "") if runs else ""
        if tag and update_of(tag) >= at_least:
            return update_of(tag)
        time.sleep(0.5)
    raise AssertionError(f"no checkpoint of update {at_least} (the run ended with {proc.poll()})")


def launch(tmp_path):
    args = [*ARGS, f"hydra.run.dir={tmp_path}/outputs/${{now:%H-%M-%S-%f}}"]
    return subprocess.Popen([sys.executable, str(ROOT / "run.py"), *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip


@pytest.mark.slow
def test_two_ranks_train_one_run_that_survives_a_preemption_and_a_killed_rank(tmp_path, store):
    client = MlflowClient(store)
    # SIGTERM to the launcher (a scheduler's preemption): it passes it on, rank 0 checkpoints, the run is KILLED.
    proc = launch(tmp_path)
    wait_for_checkpoint(client, proc, 1)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 128 + signal.SIGTERM, out[-3000:]
    _, run = only_run(store)
    assert run.info.status == "KILLED" and "preempted" in run.data.tags[STOP_REASON_TAG]
    first = update_of(run.data.tags[CHECKPOINT_TAG])

    # Resumed, then one rank SIGKILLed (the kernel's OOM killer): the other stops within seconds, not at a timeout.
    proc = launch(tmp_path)
    wait_for_checkpoint(client, proc, first + 1)
    ranks = ranks_of(proc.pid)
    assert sorted(ranks) == [0, 1], ranks
    os.kill(ranks[1], signal.SIGKILL)
    killed = time.monotonic()
    out = proc.communicate(timeout=120)[0]
    assert time.monotonic() - killed < RANK_EXITS_WITHIN_S, out[-3000:]
    assert proc.returncode == 76, out[-3000:]
    # The launcher names rank 1 and its signal if it saw that death first, else rank 0 says what failed.
    assert "resumed from update" in out and re.search(r"rank lost: (rank 1 \(pid \d+\) ended by SIGKILL|.*failed)", out)
    _, run = only_run(store)
    assert run.info.status == "KILLED" and "rank lost" in run.data.tags[STOP_REASON_TAG]
    kept = update_of(run.data.tags[CHECKPOINT_TAG])
    assert kept > first

    # Another world size is refused in one line; the same one resumes the run to its end, each step logged once.
    other = cli([*ARGS[:-1], "distributed.procs=1"], cwd=tmp_path, fresh=True)
    assert other.returncode == 2
    assert "was trained on 2 ranks and this launch has 1" in other.stderr + other.stdout
    out = cli(ARGS, cwd=tmp_path, fresh=True)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert f"resumed from update {kept}" in out.stdout + out.stderr
    client, run = only_run(store)
    assert run.info.status == "FINISHED"
    assert run.data.params["distributed.world_size"] == "2" and run.data.params["distributed.envs_per_rank"] == "2"
    for key in ("perf/sps", "int/reward_mean", "ext/episodes"):
        assert steps_of(client, run.info.run_id, key) == [128 * k for k in range(1, UPDATES + 1)], key


@pytest.mark.slow
def test_torchrun_trains_the_run_that_distributed_procs_trains(tmp_path, store):
    env = {**os.environ, "MLFLOW_TRACKING_URI": store}
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                str(ROOT / "run.py"), "scale=smoke", "progress=false", f"hydra.run.dir={tmp_path}/outputs"]  # fmt: skip
    out = subprocess.run(torchrun, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (out.stdout + out.stderr).count("finished Breakout-rf-s0") == 1  # one run, its closing line said once
    client, run = only_run(store)
    assert run.info.status == "FINISHED" and run.data.params["distributed.world_size"] == "2"
    assert steps_of(client, run.info.run_id) == [128, 256]
    # `distributed.procs=2` launches the same run: its run_key is this one's (`distributed` is volatile).
    procs = run_key(validate(compose_config(["scale=smoke", "progress=false", "distributed.procs=2"])))
    assert run.data.tags[RUN_KEY_TAG] == procs


def test_one_process_is_a_world_of_one_that_runs_what_it_is_given():
    assert join(Config()) is SOLO
    assert leader_does(SOLO, lambda: 7) == 7
    with pytest.raises(ZeroDivisionError):
        leader_does(SOLO, lambda: 1 / 0)


def test_an_error_that_cannot_travel_to_the_other_ranks_goes_as_its_message():
    class Local(Exception):
        def __reduce__(self):
            raise TypeError("not picklable")

    sent = portable(Local("the store said no"))
    assert isinstance(sent, RuntimeError) and str(sent) == "Local: the store said no"
    assert portable(None) is None and isinstance(portable(ValueError("x")), ValueError)


def test_the_rank_a_signal_killed_is_named_rather_than_the_one_that_stopped_because_of_it():
    def ended(exitcode, pid, timestamp):
        return SimpleNamespace(exitcode=exitcode, pid=pid, timestamp=timestamp)

    err = SimpleNamespace(failures={0: ended(76, 41, 1), 1: ended(-9, 42, 2)})
    assert failure(err) == "rank 1 (pid 42) ended by SIGKILL"
    err.failures = {0: ended(2, 41, 1), 1: ended(2, 42, 0)}
    assert failure(err) == "rank 1 (pid 42) exited with status 2"
