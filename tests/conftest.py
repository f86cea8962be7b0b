"""Shared fixtures: composing the real conf/, throw-away MLflow stores, running the CLI, the suite's budget."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from curiosity import process, schema
from curiosity.study.configstore import register_configs
from tests.zygote import Forked, Zygote, under_coverage

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"

# A shell starts a background job with SIGINT ignored, and every process the suite starts would inherit
# that (Python keeps an ignored SIGINT ignored, as a run must): the Ctrl-C tests would then see runs
# that cannot be interrupted. The suite's processes take Ctrl-C back, as a terminal's job has it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The whole suite's budget on 2 cores (docs/tests.md), and the inner loop's (`pytest -m "not slow"`).
SUITE_BUDGET_S = 12 * 60
FAST_BUDGET_S = 2 * 60

# For tests of plumbing (checkpoints, resume, signals, outages, launchers), not of learning: one PPO
# epoch of two minibatches an update instead of scale=smoke's 3 x 4, a third of an update's time; and
# scale=smoke's 128 steps an update from 4 envs of 32 steps, not 8 of 16: an Atari env's set-up loads its
# ROM twice (seeding it on the first reset loads it again), longer than the env's whole share of a run.
PLUMBING_ENVS = 4
PLUMBING = ["agent.update_epochs=1", "agent.num_minibatches=2", f"scale.num_envs={PLUMBING_ENVS}", "scale.num_steps=32"]


def compose_config(overrides=(), sweep: str | None = None):
    """The composed DictConfig of these overrides, exactly as run.py would see it; with `sweep`, one job
    of sweeps/<sweep>.yaml (its sweeper's params given as overrides), as `run.py -cd sweeps -cn <sweep>` runs it."""
    GlobalHydra.instance().clear()
    config_dir, name = (ROOT / "sweeps", sweep) if sweep else (CONF, "config")
    search = [f"hydra.searchpath=[file://{CONF}]"] if sweep else []
    try:
        with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
            return compose(config_name=name, overrides=[*search, *overrides])
    finally:
        GlobalHydra.instance().clear()


@pytest.fixture
def compose_cfg():
    """compose_cfg(overrides) -> the composed DictConfig, exactly as run.py would see it."""
    return compose_config


@pytest.fixture(scope="session")
def new_store_file(tmp_path_factory) -> Path:
    """A SQLite file that MLflow has just initialised (its tables and migrations, the Default experiment)."""
    from mlflow import MlflowClient

    path = tmp_path_factory.mktemp("new-store") / "mlflow.db"
    MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


def copy_of_new_store(new_store_file: Path, folder: Path) -> str:
    """The URI of a copy of the initialised store in `folder`: migrating a new file takes seconds, a copy none."""
    shutil.copyfile(new_store_file, folder / "mlflow.db")
    return f"sqlite:///{folder / 'mlflow.db'}"


@pytest.fixture
def store(tmp_path, monkeypatch, new_store_file):
    """A new SQLite MLflow store; MLFLOW_TRACKING_URI points at it for this test and its subprocesses.

    A copy of one MLflow initialised once per session. Tests of what happens to a file that does not
    exist yet take `empty_store`.
    """
    uri = copy_of_new_store(new_store_file, tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return uri


@pytest.fixture
def empty_store(tmp_path, monkeypatch):
    """The URI of a SQLite MLflow store whose file does not exist yet, in MLFLOW_TRACKING_URI."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return uri


_background: list = []  # subprocess.Popen or zygote.Forked
_zygote: Zygote | None = None


def cli(args, cwd, timeout=300, env=None, **popen):
    """Run `python run.py ARGS` as a user would (in os.environ, or `env`); returns CompletedProcess
    (or a Popen-like process with background=True).

    Forked from a zygote that has run.py's imports done (tests/zygote.py) where that runs exactly what a
    fresh interpreter would; `fresh=True` (or an environment the zygote cannot give) starts one.
    """
    env = cli_env(env)
    args = [*args, f"hydra.run.dir={cwd}/outputs/${{now:%H-%M-%S-%f}}"]
    cmd = [sys.executable, str(ROOT / "run.py"), *args]
    background, zygote = popen.pop("background", False), None if popen.pop("fresh", False) else zygote_for(env)
    if zygote is not None:
        files = Path(tempfile.mkdtemp(prefix="cli-"))
        proc = zygote.start(args, cwd, env, files / "stdout", files / "stderr", session=background)
        if background:
            _background.append(proc)
            return proc
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(30)
            raise
        out, err = ((files / name).read_text() for name in ("stdout", "stderr"))
        shutil.rmtree(files, ignore_errors=True)
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    if background:
        # Its own process group, so a test can kill it with every worker it started.
        proc = subprocess.Popen(
            cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        _background.append(proc)
        return proc
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def cli_env(env=None) -> dict[str, str]:
    """The environment of a `cli()` run: `env` (default os.environ), no telemetry, Hydra's short errors."""
    return {**(os.environ if env is None else env), "MLFLOW_DISABLE_TELEMETRY": "true", "HYDRA_FULL_ERROR": "0"}


def zygote_for(env: dict[str, str]) -> Zygote | None:
    """This worker's zygote, if a child of it would run with `env` as a fresh interpreter would; under
    coverage never."""
    global _zygote
    if under_coverage():
        return None
    if _zygote is None:
        _zygote = Zygote(env)
    return _zygote if _zygote.serves(env) else None


def pytest_unconfigure(config):
    if _zygote is not None:
        _zygote.close()


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test():
    """A background run that a failing (or timed-out) test left behind is killed with its process group."""
    yield
    while _background:
        proc = _background.pop()
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        if isinstance(proc, Forked):  # its stdout and stderr
            shutil.rmtree(proc.files, ignore_errors=True)


@pytest.fixture(autouse=True)
def _store_request_settings_stay_with_their_test():
    """A run opened in a test's own process sets MLflow's HTTP settings for its lease (run/lease.py);
    left behind, the next test's runs would inherit them as if a user had exported them."""
    saved = {name: value for name, value in os.environ.items() if name.startswith("MLFLOW_HTTP_REQUEST_")}
    yield
    for name in [name for name in os.environ if name.startswith("MLFLOW_HTTP_REQUEST_")]:
        os.environ.pop(name)
    os.environ.update(saved)


def runs_of(uri, experiment="curiosity"):
    """(client, the sweeps' parent runs, every other run) of an experiment in the store at `uri`."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs([exp.experiment_id]) if exp else []
    parents = [r for r in runs if r.data.tags.get("is_sweep") == "true"]
    children = [r for r in runs if r.data.tags.get("is_sweep") != "true"]
    return client, parents, children


def run_sweep(name, *overrides, cwd, env=None):
    """Run the sweep file sweeps/<name>.yaml with these overrides; returns the sweep's name in MLflow."""
    out = cli(["-cd", str(ROOT / "sweeps"), "-cn", name, *overrides], cwd=cwd, timeout=900, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    return re.search(r"sweep (\S+): MLflow parent run", out.stderr + out.stdout).group(1)


METRIC_PREFIXES = ("int/", "ext/", "loss/", "ppo/", "perf/", "feat/")


def unnamed_metrics(run) -> set[str]:
    """The metrics of an MLflow run that curiosity/schema.py does not name: none, for a run of any family."""
    named = {v for k, v in vars(schema).items() if k.isupper() and isinstance(v, str) and v.startswith(METRIC_PREFIXES)}
    return set(run.data.metrics) - named - {schema.env_metric(extra) for extra in schema.EPISODE_EXTRAS}


# -- scheduling and the suite's budget -------------------------------------------------------------------

# OpenMP threads that wait for work sleep at once instead of spinning: the suite runs several torch
# processes per core (a worker's trainer beside its env workers or a server), where a spinning thread
# only takes the core from the one with work. Set before torch loads libgomp; subprocesses inherit it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# Python's own default: the suite's some 200 subprocesses compile the package once, not once each.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
process.configure()  # as every entry point does first (curiosity/process.py), before torch loads
register_configs()  # as run.py does: the tests compose the real conf/


def pytest_configure(config):
    """Each xdist worker, and every process its tests start, on its own share of the cores.

    Two workers on two cores would otherwise each start trainers that take every core (threads=0),
    four threads on two cores. Pinned, a worker's runs see one core, as a one-core SLURM job does.
    """
    worker = getattr(config, "workerinput", None)
    if worker is None or not hasattr(os, "sched_setaffinity"):
        return
    cores, count = sorted(os.sched_getaffinity(0)), int(worker["workercount"])
    index, share = int(worker["workerid"].removeprefix("gw")), len(cores) // count
    if share >= 1:
        os.sched_setaffinity(0, cores[index * share : (index + 1) * share])


def pytest_collection_modifyitems(session, config, items):
    """The modules that are one xdist group (a store trained once, services started once) go first, then
    the modules with end-to-end runs, then the rest.

    Each group is one worker's indivisible stretch of minutes; single tests fill the other worker
    meanwhile, and the second-long ones come last, so that neither worker waits alone at the end on a
    minute-long run. A module's tests stay together and in their order, so its module fixtures set up
    once in a serial run too.
    """
    grouped = {item.module for item in items if item.get_closest_marker("xdist_group")}
    slow = {item.module for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: (item.module not in grouped, item.module not in slow))  # stable within each


def pytest_sessionstart(session):
    session.config._curiosity_started = time.time()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The total against the budget, under the 20 slowest tests (--durations=20 in pyproject.toml)."""
    if hasattr(config, "workerinput") or not hasattr(config, "_curiosity_started"):
        return
    elapsed = time.time() - config._curiosity_started
    ran = sum(len(terminalreporter.stats.get(k, [])) for k in ("passed", "failed", "error", "skipped"))
    fast = "not slow" in (config.getoption("markexpr") or "")
    budget, tier = (FAST_BUDGET_S, "the fast tier") if fast else (SUITE_BUDGET_S, "the whole suite")
    verdict = "within" if elapsed <= budget else "OVER"
    terminalreporter.write_sep("=", "suite budget")
    terminalreporter.write_line(
        f"{ran} tests in {elapsed / 60:.1f} min with {config.getoption('numprocesses', None) or 1} worker(s): "
        f"{verdict} {tier}'s budget of {budget / 60:.0f} min on 2 cores"
    )
