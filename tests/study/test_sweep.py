"""curiosity/study/sweep.py: sweep files, dry runs, parallel launchers, idempotent re-runs, one
parent run for two launches."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys

import pytest
import yaml
from mlflow import MlflowClient

from analysis.__main__ import main as analysis_main
from tests.conftest import PLUMBING, ROOT, cli, runs_of
from tests.servers import wait_for


def grid_size(args=()) -> int:
    """Jobs a multirun would launch: the product of the sweeper params (configs) and the CLI sweeps."""
    cmd = [sys.executable, str(ROOT / "run.py"), *args, "--cfg", "hydra", "--package", "hydra.sweeper.params"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
    params = yaml.safe_load(out.stdout.split("\n", 1)[1]) or {}  # first line: '# @package hydra.sweeper.params'
    for o in (a for a in args if "=" in a and not a.startswith("-")):
        key, value = o.split("=", 1)
        params[key] = value
    return len(list(itertools.product(*[str(v).split(",") for v in params.values()])))


def test_sweep_files_say_how_to_run_them_and_what_they_feed():
    for path in sorted((ROOT / "sweeps").glob("*.yaml")):
        head = path.read_text().splitlines()[:8]
        assert any(f"-cn {path.stem}" in line for line in head), path
        assert any("Feeds" in line for line in head), path
        assert any("scale=laptop" in line for line in head), path


def test_sweep_file_grid_sizes():
    sweeps = str(ROOT / "sweeps")
    assert grid_size(["-cd", sweeps, "-cn", "fig2"]) == 8 * 4 * 3
    assert grid_size(["-cd", sweeps, "-cn", "atari48"]) == 48 * 2 * 2 * 3
    assert grid_size(["-cd", sweeps, "-cn", "sparse"]) == 5 * 2 * 3
    assert grid_size(["-cd", sweeps, "-cn", "maze"]) == 2 * 2 * 3  # extrinsic, ext_int x rf, idf x 3 seeds
    assert grid_size(["-cd", sweeps, "-cn", "fig2", "seed=0"]) == 8 * 4


@pytest.mark.slow
def test_sweep_file_dry_run(tmp_path, store):
    out = cli(["-cd", str(ROOT / "sweeps"), "-cn", "sparse", "dry_run=true", "scale=laptop", "hydra/launcher=basic"],
              cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line for line in out.stdout.splitlines() if line.startswith("dry-run ")]
    assert len(lines) == 30 and all("scale=laptop" in line for line in lines)
    assert {line.split()[3] for line in lines} == {"agent=extrinsic", "agent=ext_int"}


SWEEP = ["-m", "scale=smoke", "env.game=Pong,Breakout", "feat=rf,idf", "progress=false"]


@pytest.mark.slow
def test_a_parallel_sweep_into_a_new_store_killed_midway_reruns_only_the_rest_then_nothing(
    tmp_path, empty_store, capsys
):
    # Two writers at once into a SQLite file that does not exist yet (MLflow's race on a new file), a
    # kill -9 of the launcher and its joblib workers once a job has finished, the status of what it left,
    # the re-run that trains only the rest, one that trains nothing, and a preview of a second seed.
    grid = [*SWEEP, *PLUMBING, "scale.total_steps=768", "checkpoint_minutes=0"]
    sweep = [*grid, "hydra.launcher.n_jobs=2"]  # two writers at once, however many cores this worker has
    proc = cli(sweep, cwd=tmp_path, background=True)

    def jobs():  # read from the job folders: a client of this test's would be a third writer of the new file
        return list(tmp_path.glob("multirun/*/*/*/.hydra")), list(tmp_path.glob("multirun/*/*/*/outcome.json"))

    wait_for(lambda: proc.poll() is not None or jobs()[1], 300, "a job to finish")
    started, _ = jobs()
    os.killpg(proc.pid, signal.SIGKILL)  # the launcher and its joblib workers (smoke envs step in-process)
    proc.wait(timeout=30)
    assert len(started) < 4, "every job had started: nothing left for the re-run to start"
    _, [parent], children = runs_of(empty_store)
    done_before = {r.info.run_id for r in children if r.info.status == "FINISHED"}
    assert 1 <= len(done_before) < 4, [r.info.status for r in children]
    killed = [r for r in children if r.info.status == "RUNNING"]  # their trainers died with the launcher
    status = sweep_status(parent.data.tags["sweep"], capsys)
    want = {"finished": len(done_before), "training": 0, "stopped": 0, "stale": len(killed), "failed": 0,
            "not started": 4 - len(children)}  # fmt: skip
    assert {state: status[state] for state in want} == want, status
    assert status["lines"].count("re-launch the sweep to resume it") == len(killed), status["lines"]

    out = cli(sweep, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    logs = "".join(p.read_text() for p in tmp_path.glob("multirun/*/*/*/run.log")) + out.stdout + out.stderr
    assert "database is locked" not in logs and "OperationalError" not in logs
    summary = next(line for line in out.stdout.splitlines() if line.startswith("sweep: 4 jobs"))
    assert summary == f"sweep: 4 jobs: {len(done_before)} already finished, {4 - len(done_before)} finished"
    client, [parent], children = runs_of(empty_store)
    assert len(children) == 4 and all(r.info.status == "FINISHED" for r in children)
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    assert {(r.data.tags["env"], r.data.tags["feat"]) for r in children} == set(
        itertools.product(["Pong", "Breakout"], ["rf", "idf"])
    )
    assert parent.info.status == "FINISHED" and parent.data.tags["sweep"] == children[0].data.tags["sweep"]
    for run in children:  # each update once: the resumed runs did not repeat theirs
        steps = [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")]
        assert sorted(steps) == [128 * k for k in range(1, 7)]
    assert sweep_status(parent.data.tags["sweep"], capsys)["finished"] == 4
    # The dashboard: a model-training experiment (not MLflow 3's GenAI default), the sweep described.
    experiment = client.get_experiment(parent.info.experiment_id)
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"
    note = parent.data.tags["mlflow.note.content"]
    assert "python run.py -m scale=smoke env.game=Pong,Breakout feat=rf,idf progress=false" in note
    assert "**env.game**: Pong, Breakout" in note and "4 jobs" in note

    again = cli([*grid, "hydra/launcher=basic"], cwd=tmp_path)  # another launcher: still the same sweep
    assert again.returncode == 0, again.stderr[-3000:]
    assert "sweep: 4 jobs: 4 already finished" in again.stdout
    _, parents, children_after = runs_of(empty_store)
    assert len(parents) == 1 and len(children_after) == 4

    # The grid with a second seed, previewed: each feat's two finished runs (Pong, Breakout) price its new ones.
    preview = cli([*grid, "seed=0,1", "dry_run=true", "hydra/launcher=basic"], cwd=tmp_path)
    assert preview.returncode == 0, preview.stderr[-3000:]
    assert "estimate: 8 jobs, 4 finished, 4 to train: " in preview.stdout
    cores = children[0].data.tags["cores"]
    priced = f"from 2 finished runs of these settings in the store (cpu, {cores} core"
    assert preview.stdout.count("  2 runs at ") == 2 and preview.stdout.count(priced) == 2, preview.stdout


def sweep_status(sweep: str, capsys) -> dict:
    """`python -m analysis <sweep> --status`: each state's count (from its line), and the whole output."""
    capsys.readouterr()
    assert analysis_main([sweep, "--status"]) == 0
    lines = capsys.readouterr().out
    counts = re.findall(r"^  (finished|training|stopped|stale|failed|not started) +(\d+)$", lines, re.MULTILINE)
    return {"lines": lines} | {state: int(n) for state, n in counts}


@pytest.mark.slow
def test_failed_cell_does_not_stop_the_others(tmp_path, store):
    out = cli(["-m", "scale=smoke", "env.game=Pong,Breakot", "hydra/launcher=basic"], cwd=tmp_path)
    assert out.returncode != 0
    assert "sweep: 2 jobs: 1 failed, 1 finished" in out.stdout
    # The job's own overrides (Hydra leaves the hydra.* ones out), then its one-line reason.
    assert "FAILED job 1 [scale=smoke env.game=Breakot]: ConfigError: unknown Atari game" in out.stdout
    assert "unknown Atari game env.game='Breakot'" in out.stdout
    _, _, children = runs_of(store)
    assert [r.data.tags["env"] for r in children] == ["Pong"] and children[0].info.status == "FINISHED"
    outcome = json.loads(next(tmp_path.rglob("1/outcome.json")).read_text())
    assert outcome["status"] == "failed" and "Breakot" in outcome["error"]
    assert (
        out.stderr.strip()
        .splitlines()[-1]
        .startswith(  # the sweep's last line: what to do
            "1 of 2 jobs did not finish: fix what their lines above say, then run the same command again: it resumes"
        )
    )


@pytest.mark.slow
def test_random_baseline_is_one_run_per_game_and_seed(tmp_path, store):
    out = cli(
        ["-m", "agent=random", "feat=rf,idf", "env.game=Pong", "scale=smoke", "hydra/launcher=basic"], cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "sweep: 2 jobs: 1 already finished, 1 finished" in out.stdout
    client, _, [run] = runs_of(store)
    assert (run.data.tags["agent"], run.data.tags["feat"], run.info.run_name) == ("random", "none", "Pong-random-s0")
    assert {"ext/episodes", "perf/sps"} <= set(run.data.metrics) and "loss/total" not in run.data.metrics


@pytest.mark.slow
def test_two_launches_of_one_sweep_share_its_parent_run_and_not_an_output_directory(tmp_path, empty_store):
    # The launches race for the parent run and the output dir, not their launcher's.
    args = ["-m", "scale=smoke", "scale.total_steps=128", "progress=false", "hydra/launcher=basic"]
    procs = [cli(args, cwd=tmp_path, background=True) for _ in range(2)]
    codes = [p.wait(timeout=300) for p in procs]
    assert codes == [0, 0], [log.read_text()[-2000:] for log in tmp_path.rglob("*.log")]
    sweep_dirs = sorted((tmp_path / "multirun").glob("*/*"))
    assert len(sweep_dirs) == 2  # Hydra's default names (to the second) would have given both the same one
    parents = {(d / "mlflow_parent_run_id").read_text() for d in sweep_dirs}
    client = MlflowClient(empty_store)
    exp = client.get_experiment_by_name("curiosity").experiment_id
    [parent] = client.search_runs([exp], "tags.is_sweep = 'true'")  # the other launch's parent was deleted
    assert parents == {parent.info.run_id}
    [child] = client.search_runs([exp], "tags.run_key != ''")
    assert child.info.status == "FINISHED" and child.data.tags["mlflow.parentRunId"] == parent.info.run_id
    assert sorted(json.loads(o.read_text())["status"] for o in tmp_path.rglob("outcome.json"))[-1] == "finished"
