"""analysis/__main__.py: `python -m analysis` on targets that are not sweeps, or do not exist."""

from __future__ import annotations

import pytest

from analysis.__main__ import main as analysis_main
from tests.analysis.public import public_run, sweep_parent


@pytest.mark.xdist_group("analysis")
def test_unknown_target_lists_what_exists(study_store, tmp_path):
    uri, parent = study_store
    with pytest.raises(SystemExit, match="no sweep, parent run or experiment named 'nope'") as err:
        analysis_main(["nope", "--out", str(tmp_path / "x"), "--tracking-uri", uri])
    assert parent.data.tags["sweep"] in str(err.value)


def test_targets_that_are_not_sweeps_get_one_line_and_a_non_zero_exit(client, store, tmp_path):
    parent = sweep_parent(client, name="grid")
    child = public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    lone = client.create_run(parent.info.experiment_id, run_name="lone").info.run_id
    empty = sweep_parent(client, name="empty")

    def cli(target):
        with pytest.raises(SystemExit) as err:
            analysis_main([target, "--out", str(tmp_path / "out"), "--tracking-uri", store, "--no-log"])
        message = str(err.value)
        assert err.value.code != 0 and "\n" not in message and "Traceback" not in message
        return message

    assert cli("0" * 32) == f"no run {'0' * 32} in {store}"
    assert cli(child) == f"run {child} is one job of sweep 'grid': analyse the sweep (python -m analysis grid)"
    assert (
        cli(lone) == f"run {lone} is a single run, not a sweep: analyse its experiment (python -m analysis curiosity)"
    )
    assert cli(empty.info.run_id) == f"empty: no runs in {store} yet"
    assert cli("empty") == f"empty: no runs in {store} yet"
