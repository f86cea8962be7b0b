"""analysis/checks.py: which runs of a study count, and one true line for each that does not."""

from __future__ import annotations

import pytest

from analysis import tables
from analysis.checks import matches, runs_of_cells
from analysis.load import load_study
from tests.analysis.public import public_run, sweep_parent
from tests.analysis.tracked import log_run, make_parent, ramp


@pytest.mark.xdist_group("analysis")
def test_issues_missing_failed_running_and_mixed_settings(compose_cfg, store, tmp_path):
    parent = make_parent(store, ["feat=rf", "seed=0,1,2"], {"env.game": "Pong"}, tmp_path)
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 0, ramp(1, 2), parent)
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 1, ramp(1, 3), parent, status="RUNNING")
    log_run(compose_cfg, store, "Pong", "curiosity", "rf", 3, ramp(1, 9), parent, extra=["scale.total_steps=512"])
    study = load_study(parent.info.run_id, store)
    text = "\n".join(study.issues)
    assert "missing cell (no run): env.game=Pong feat.kind=rf seed=2" in text
    assert "still running, left out: Pong-rf-s1" in text
    assert "Pong/rf: runs with different settings (scale.total_steps)" in text
    # Kept apart, never averaged, each labelled by what differs.
    assert sorted(study.finished().method) == ["rf (scale.total_steps=256)", "rf (scale.total_steps=512)"]
    finals = tables.final_returns(study).set_index("method")
    assert finals.loc["rf (scale.total_steps=256)", "seeds"] == 1
    assert finals.loc["rf (scale.total_steps=512)", "mean"] == pytest.approx(9.0)


def test_cells_the_filter_leaves_out_are_not_missing(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong,Breakout,Seaquest"})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    public_run(client, parent, "Breakout", 0, [1.0, 2.0, 3.0])
    filtered = load_study(parent.info.run_id, store, filter_string="tags.env = 'Pong'")
    assert list(filtered.finished().env) == ["Pong"]
    missing = [i for i in filtered.issues if i.startswith("missing cell")]
    assert missing == ["missing cell (no run): env.game=Seaquest feat.kind=rf"]  # really missing; Breakout is not


def test_short_and_one_point_runs_are_listed_and_left_out(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1,2")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    short = public_run(client, parent, "Pong", 1, [1.0, 50.0], steps=[100, 200])  # budget 300
    single = public_run(client, parent, "Pong", 2, [70.0], steps=[300])
    study = load_study(parent.info.run_id, store)
    assert f"short run, left out: Pong-rf-s1 ({short}) ends at step 200 of its budget 300" in study.issues
    assert f"curve of 1 point, left out: Pong-rf-s2 ({single})" in study.issues
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 1 and finals.loc["Pong", "mean"] == pytest.approx(3.0)
    grid_end = study.curves.frames.max()
    assert grid_end == 4 * 300  # the grid is not cut to the short run's 800 frames


def test_a_return_that_ends_in_nan_is_listed_and_left_out(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1")
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    broken = public_run(client, parent, "Pong", 1, [1.0, 90.0, float("nan")])
    study = load_study(parent.info.run_id, store)
    assert f"ext/return_mean ends in NaN, left out: Pong-rf-s1 ({broken})" in study.issues
    finals = tables.final_returns(study).set_index("env")
    assert finals.loc["Pong", "seeds"] == 1 and finals.loc["Pong", "mean"] == pytest.approx(
        3.0
    )  # not 90, its last finite


def test_a_return_that_ends_in_nan_has_that_one_reason_and_is_not_called_silent(client, store):
    parent = sweep_parent(client, params={"env.game": "Pong"}, overrides="feat=rf seed=0,1")
    steps = [100 * k for k in range(1, 21)]
    public_run(client, parent, "Pong", 0, [float(k) for k in range(20)], steps=steps)
    broken = public_run(client, parent, "Pong", 1, [float(k) for k in range(19)] + [float("nan")], steps=steps)
    study = load_study(parent.info.run_id, store)
    assert [i for i in study.issues if "Pong-rf-s1" in i] == [
        f"ext/return_mean ends in NaN, left out: Pong-rf-s1 ({broken})"
    ]
    assert not [i for i in study.issues if i.startswith("no episode finished")]


def test_a_running_run_whose_lease_is_dead_is_called_stale_and_a_live_one_still_running(client, store):
    import socket
    import subprocess
    import sys
    import time

    parent = sweep_parent(client, params={"env.game": "Pong,Breakout,Seaquest"})
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leases = {
        "Pong": ("node-7:4242:abcd1234", time.time() - 86_400),  # expired a day ago, on another node
        "Breakout": (f"{socket.gethostname()}:{dead.pid}:abcd1234", time.time() + 60),  # its process is gone
        "Seaquest": ("node-7:4243:abcd1234", time.time() + 60),  # renewed: still training
    }
    ids = {}
    for env, (holder, expires) in leases.items():
        ids[env] = public_run(client, parent, env, 0, [1.0, 2.0], steps=[100, 200], status="RUNNING")
        client.set_tag(ids[env], "lease", holder)
        client.set_tag(ids[env], "lease_expires", f"{expires:.3f}")
    study = load_study(parent.info.run_id, store)
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(leases["Pong"][1]))
    assert (
        f"stale (lease expired {when}): probably dead; re-launch the sweep to resume it; left out: "
        f"Pong-rf-s0 ({ids['Pong']})" in study.issues
    )
    assert (
        f"stale (its trainer, pid {dead.pid} on this host, is gone): probably dead; re-launch the sweep to resume "
        f"it; left out: Breakout-rf-s0 ({ids['Breakout']})" in study.issues
    )
    assert f"still running, left out: Seaquest-rf-s0 ({ids['Seaquest']})" in study.issues
    assert not [i for i in study.issues if "still running" in i and ("Pong" in i or "Breakout" in i)]


def test_each_cells_runs_are_found_by_lookup_as_matching_each_run_finds_them():
    rows = [
        {"config.feat.kind": "rf", "config.seed": "0", "config.agent.name": "curiosity"},
        {"config.feat.kind": "RF", "config.seed": "0.0", "config.agent.name": "curiosity"},  # case, 0 == 0.0
        {"config.feat.kind": "idf", "config.seed": "1", "config.agent.name": "curiosity"},
        {"config.feat.kind": "rf", "config.seed": "0", "config.agent.name": "random"},  # fills every feat's cell
        {"config.feat.kind": "rf", "config.agent.name": "curiosity"},  # no seed param: fills no cell
        {"config.feat.kind": "rf", "config.seed": float("nan"), "config.agent.name": "curiosity"},  # nor NaN
    ]
    cells = [{"feat.kind": feat, "seed": seed} for feat in ("rf", "idf") for seed in ("0", "1")]
    found = runs_of_cells(rows, cells)
    assert found == [[row for row in rows if matches(row, cell)] for cell in cells]
    assert found[0] == [rows[0], rows[1], rows[3]] and found[2] == [rows[3]] and found[3] == [rows[2]]
    assert runs_of_cells(rows, [{"seed": "0"}]) == [[rows[0], rows[1], rows[3]]]  # no feat key: each run once
    assert runs_of_cells(rows, []) == []
