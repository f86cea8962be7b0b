"""Importing the package changes nothing in the process; `curiosity.process.configure()`, the one set-up
call every entry point makes first, sets up the process once, and `register_configs()` fills Hydra's
ConfigStore once. All checked in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from tests.conftest import ROOT

PROBE = """
import importlib, json, logging, os, pkgutil, sys
import gymnasium, mlflow, pettingzoo  # each sets a variable of its own on import: theirs, not ours
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

def state():
    return {"env": dict(os.environ), "factory": logging.getLogRecordFactory(), "pid": OmegaConf.has_resolver("pid"),
            "schema": sorted(name for name in ConfigStore.instance().repo if name in ("base_config.yaml", "paper_env"))}

def changes(before, after):
    env = sorted(k for k in set(before["env"]) | set(after["env"]) if before["env"].get(k) != after["env"].get(k))
    return {"env": env, "factory": before["factory"] is not after["factory"], "pid": after["pid"],
            "schema": after["schema"]}

before = state()
import curiosity, analysis
modules = sorted(m.name for p in (curiosity, analysis) for m in pkgutil.walk_packages(p.__path__, p.__name__ + "."))
for name in modules:
    importlib.import_module(name)
imported = state()
from curiosity import process
process.configure()
configured = state()
process.configure()
again = state()
from curiosity.study.configstore import register_configs
register_configs()
registered = state()
register_configs()
print(json.dumps({"modules": modules, "import": changes(before, imported), "configure": changes(imported, configured),
                  "again": changes(configured, again), "registered": changes(again, registered),
                  "registered_again": changes(registered, state())}))
"""

# What configure() sets, cleared from the probe's environment so that a module setting one is seen.
ITS_VARIABLES = ("MLFLOW_", "THP_MEM_ALLOC_ENABLE")


def probe() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(ITS_VARIABLES) and k != "DISPLAY"}
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_every_module_changes_nothing_and_configure_sets_up_the_process_once():
    found = probe()
    assert {
        "curiosity.run.trainer",
        "curiosity.run.tracker",
        "curiosity.study.sweep",
        "curiosity.envs.maze_world",
    } <= set(found["modules"])
    assert {"analysis.report", "analysis.__main__"} <= set(found["modules"])
    nothing = {"env": [], "factory": False, "pid": False, "schema": []}
    assert found["import"] == nothing  # no variable, log-record factory, resolver or config registration
    assert found["configure"] == {
        "env": ["MLFLOW_DISABLE_TELEMETRY", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR",
                "MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "THP_MEM_ALLOC_ENABLE"],
        "factory": True, "pid": True, "schema": [],
    }  # fmt: skip
    assert found["again"] == {**nothing, "pid": True}  # once only
    schema = ["base_config.yaml", "paper_env"]
    assert found["registered"] == {**nothing, "pid": True, "schema": schema}
    assert found["registered_again"] == {**nothing, "pid": True, "schema": schema}  # once only


def test_a_zombie_is_not_alive():
    from curiosity.process import alive

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.time() + 30
    while time.time() < deadline and open(f"/proc/{child.pid}/stat").read().rpartition(")")[2].split()[0] != "Z":
        time.sleep(0.05)  # exited, not yet reaped: a zombie, as a killed trainer whose launcher died stays
    assert not alive(child.pid) and alive(os.getpid())
    child.wait()
    assert not alive(child.pid)
