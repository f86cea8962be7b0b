"""curiosity/study/preview.py: a sweep's dry run without Hydra's per-job compositions prints what Hydra's
own path prints, for the same configs, in seconds; what it does not cover goes to Hydra's path."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from mlflow import MlflowClient

from curiosity.run.store import prepare_experiment
from curiosity.schema import ALWAYS_LOGGED, RUN_KEY_TAG, run_key
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli, cli_env, compose_config

pytestmark = pytest.mark.slow

HYDRA_LOG = re.compile(r"^\[\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+\]\[")  # Hydra's own log lines, with their times


def key_of(overrides: list[str]) -> str:
    return run_key(validate(compose_config(overrides)))


def hydras_own_path(args: list[str], cwd) -> subprocess.CompletedProcess:
    """run.py as `python run.py ARGS` runs it, with the preview turned away: Hydra launches every job."""
    env = {**cli_env(), "PYTHONPATH": str(ROOT)}
    code = ("import runpy, curiosity.study.preview as preview; preview.preview = lambda *args: False; "
            f"runpy.run_path({str(ROOT / 'run.py')!r}, run_name='__main__')")  # fmt: skip
    cmd = [sys.executable, "-c", code, *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_preview_prints_byte_for_byte_what_hydras_per_job_composition_prints(tmp_path, store):
    # Group choices (feat, agent) and values (env.game, seed) swept, a Hydra setting, a random baseline
    # that two feats share, and a store with one cell finished and one half trained.
    grid = ["-m", "env.game=Pong,Breakout", "feat=rf,idf", "agent=curiosity,random", "seed=3", "scale=laptop",
            "hydra/launcher=basic", "hydra.job.chdir=false", "dry_run=true"]  # fmt: skip
    client = MlflowClient(store)
    experiment = prepare_experiment(store, "curiosity")
    done = client.create_run(experiment, tags={RUN_KEY_TAG: key_of(["env.game=Pong", "scale=laptop", "seed=3"])})
    client.set_terminated(done.info.run_id, "FINISHED")
    half = client.create_run(experiment, tags={RUN_KEY_TAG: key_of(["env.game=Breakout", "feat=idf", "scale=laptop",
                                                                     "seed=3"])})  # fmt: skip
    client.log_metric(half.info.run_id, ALWAYS_LOGGED, 100.0, step=1_000_000)
    fast = cli(grid, cwd=tmp_path)
    assert fast.returncode == 0, fast.stderr[-3000:]
    assert not (tmp_path / "multirun").exists()  # it took the preview's path: nothing was launched
    hydra = hydras_own_path(grid, tmp_path)
    assert hydra.returncode == 0, hydra.stderr[-3000:]
    assert (tmp_path / "multirun").exists()
    reference = "".join(line for line in hydra.stdout.splitlines(keepends=True) if not HYDRA_LOG.match(line))
    assert fast.stdout == reference
    assert "state=finished" in fast.stdout and "state=resumable" in fast.stdout and "distinct runs" in fast.stdout


def test_design_card_grid_dry_runs_to_192_jobs_with_the_run_keys_hydra_composes(tmp_path, empty_store):
    out = cli(["-m", "feat=rf,idf,vae,pixels", "env=atari48", "dry_run=true"], cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line for line in out.stdout.splitlines() if line.startswith("dry-run ")]
    assert len(lines) == 192
    cells = {(line.split()[1], line.split()[2]): line.split("run_key=")[1].split()[0] for line in lines}
    assert len(cells) == 192 and len(set(cells.values())) == 192
    assert all("state=new" in line and "seed=0" in line for line in lines)
    assert "sweep: 192 jobs: 192 new" in out.stdout
    for feat in ("rf", "idf", "vae", "pixels"):  # a spread of cells, each composed by Hydra itself
        for game in ("Alien", "MontezumaRevenge", "Zaxxon"):
            assert cells[f"env={game}", f"feat={feat}"] == key_of([f"feat={feat}", "env=atari48", f"env.game={game}"])
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "multirun").exists()  # a dry run creates nothing


def test_a_cell_that_does_not_validate_goes_to_hydras_path_which_names_it(tmp_path, empty_store):
    out = cli(["-m", "agent.num_minibatches=4,5", "scale=laptop", "hydra/launcher=basic", "dry_run=true"],
              cwd=tmp_path)  # fmt: skip
    assert out.returncode != 0
    assert (tmp_path / "multirun").exists()  # launched by Hydra, job by job
    assert "agent.num_minibatches=5" in out.stdout + out.stderr and "dry-run " in out.stdout
