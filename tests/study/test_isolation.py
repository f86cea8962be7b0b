"""curiosity/study/isolation.py: one local job's training process killed outright (as the OOM killer
does) is that job's loss alone, and a killed launcher's or worker's jobs checkpoint and stop; the
summary says which cell and what to do, and the rerun resumes them."""

from __future__ import annotations

import json
import os
import signal

import pytest
from omegaconf import OmegaConf

from curiosity.run.store import prepare_experiment
from curiosity.schema import LEASE_TAG, STOP_REASON_TAG
from curiosity.study.isolation import in_child
from curiosity.study.sweep import SweepCallback
from tests.conftest import PLUMBING, cli, runs_of
from tests.servers import wait_for


def test_a_child_hands_back_its_status_and_what_it_raised():
    cfg = OmegaConf.create({"seed": 3})
    assert in_child(lambda c: f"finished {c.seed} in {os.getpid()}", cfg) != f"finished 3 in {os.getpid()}"
    assert in_child(lambda c: f"finished {c.seed}", cfg) == "finished 3"

    def interrupted(c):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # Ctrl-C in a job still stops the whole sweep
        in_child(interrupted, cfg)


def test_the_summary_lists_a_killed_job_with_what_to_do(tmp_path, capsys):
    reason = ("SIGKILL: its training process (pid 4242) was killed (the kernel's OOM killer, or kill -9); "
              "resumable from its last checkpoint: run the same command again")  # fmt: skip
    for job, status in enumerate(["finished", "killed"]):
        (tmp_path / str(job)).mkdir()
        outcome = {"job": job, "overrides": [f"seed={job}"], "status": status, "error": reason}
        (tmp_path / str(job) / "outcome.json").write_text(json.dumps(outcome))
    with pytest.raises(SystemExit, match=r"^1 of 2 jobs did not finish: fix what their lines above say"):
        SweepCallback().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    assert capsys.readouterr().out.splitlines() == [
        "sweep: 2 jobs: 1 finished, 1 killed",
        f"  KILLED job 1 [seed=1]: {reason}",
    ]


@pytest.mark.slow
def test_a_killed_job_is_its_own_loss_a_killed_launchers_jobs_checkpoint_and_stop_and_the_rerun_resumes_all(
    tmp_path, store
):
    sweep = ["-m", "scale=smoke", *PLUMBING, "scale.total_steps=1024", "checkpoint_minutes=0", "progress=false",
             "seed=0,1,2", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]  # fmt: skip  # 3 jobs of 8 updates
    prepare_experiment(store, "curiosity")
    proc = cli(sweep, cwd=tmp_path, background=True)

    def training(seed, update=1):  # the pid in the lease (host:pid:nonce) of a run past `update`'s checkpoint
        _, _, children = runs_of(store)
        run = next(r for r in children if r.data.tags["seed"] == str(seed) and "checkpoint" in r.data.tags)
        assert int(run.data.tags["checkpoint"].rsplit("-", 1)[1].removesuffix(".pt")) >= update
        return int(run.data.tags[LEASE_TAG].split(":")[1])

    # Job 0's training killed outright, as the kernel's OOM killer does: job 1 trains on, job 2 starts.
    wait_for(lambda: training(0), 240, "job 0's first checkpoint")
    killed = training(0)
    os.kill(killed, signal.SIGKILL)
    wait_for(lambda: training(2), 240, "job 2's first checkpoint")
    # Then the launcher alone, killed as the OOM killer would: its loky workers stop their jobs' training.
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    wait_for(lambda: not processes_in_group(proc.pid), 60, "the killed launcher's workers to exit")

    _, _, children = runs_of(store)
    runs = {int(r.data.tags["seed"]): r for r in children}
    reason = (f"SIGKILL: its training process (pid {killed}) was killed (the kernel's OOM killer, or kill -9); "
              "resumable from its last checkpoint: run the same command again")  # fmt: skip
    assert runs[0].info.status == "KILLED" and runs[0].data.tags[STOP_REASON_TAG] == reason
    outcome = json.loads(next(p for p in tmp_path.rglob("outcome.json") if '"seed=0"' in p.read_text()).read_text())
    assert (outcome["status"], outcome["error"]) == ("killed", reason)
    # Job 2 started after job 0's death; job 1, training beside it, may have finished before the launcher died.
    stopped = [seed for seed in (1, 2) if runs[seed].info.status != "FINISHED"]
    assert 2 in stopped and all(runs[seed].info.status == "KILLED" for seed in stopped)
    assert all(runs[seed].data.tags[STOP_REASON_TAG].startswith("SIGTERM: preempted") for seed in stopped)
    assert not any(LEASE_TAG in r.data.tags for r in children)  # each released: the rerun need not wait
    logs = [p.read_text() for p in sorted(tmp_path.glob("multirun/*/*/*/run.log"))]
    assert sum("is gone: this job checkpoints and stops" in t for t in logs) == len(stopped)

    again = cli(sweep, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    done = 2 - len(stopped)
    assert f"sweep: 3 jobs: {f'{done} already finished, ' if done else ''}{3 - done} finished" in again.stdout
    resumed = sum("resumed from update" in p.read_text() for p in tmp_path.glob("multirun/*/*/*/run.log"))
    assert resumed == 1 + len(stopped)
    client, _, children = runs_of(store)
    for run in children:
        assert run.info.status == "FINISHED"
        steps = [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")]
        assert steps == [128 * k for k in range(1, 9)]  # each step once: resumed from a checkpoint, nothing repeated


def processes_in_group(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
