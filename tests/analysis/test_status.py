"""analysis/status.py: where a sweep stands while it runs, from the store alone."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from analysis.__main__ import main as analysis_main
from tests.analysis.public import digest, public_run, sweep_parent


def test_the_status_of_a_sweep_names_each_cells_state_and_the_time_left(client, store, capsys):
    games = ["Pong", "Breakout", "Seaquest", "Venture", "Qbert", "Alien"]
    parent = sweep_parent(client, name="live", params={"env.game": ",".join(games)})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    training = public_run(client, parent, "Breakout", 0, [50.0, 50.0], steps=[100, 200], status="RUNNING",
                          metric="perf/sps")  # fmt: skip  # its trainer: this process, alive
    client.set_tag(training, "lease", f"{socket.gethostname()}:{os.getpid()}:abcd1234")
    stopped = public_run(client, parent, "Seaquest", 0, [1.0], steps=[100], status="KILLED")
    client.set_tag(stopped, "stop_reason", "Preempted: SIGTERM")
    failed = public_run(client, parent, "Venture", 0, [1.0], steps=[100], status="FAILED")
    client.set_tag(failed, "error", "Diverged: ppo/loss is nan at update 3")
    gone = public_run(client, parent, "Alien", 0, [1.0], steps=[100], status="RUNNING")
    client.set_tag(gone, "lease", "node-7:4242:abcd1234")
    client.set_tag(gone, "lease_expires", f"{time.time() - 3600:.3f}")
    before = digest(Path(store.removeprefix("sqlite:///")))
    assert analysis_main(["live", "--status"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:7] == ["live: 6 cells", *(f"  {state:<12} 1" for state in
                         ("finished", "training", "stopped", "stale", "failed", "not started"))]  # fmt: skip
    # 100 steps left of Breakout's 300, and Qbert's 300 not started, at the 50 steps/s Breakout measures: 8 s.
    assert lines[7] == ("about 1 min left at the training jobs' measured 50 agent steps/s (1 job; stopped, stale "
                        "and failed cells not counted)")  # fmt: skip
    assert "  stopped: env.game=Seaquest: Seaquest-rf-s0: Preempted: SIGTERM; re-launch the sweep to resume it" in lines
    assert "  failed: env.game=Venture: Venture-rf-s0: Diverged: ppo/loss is nan at update 3" in lines
    assert any(line.startswith("  stale: env.game=Alien: Alien-rf-s0: lease expired ") for line in lines)
    assert "  env.game=Breakout: Breakout-rf-s0, step 200 of 300, 50 agent steps/s" in lines
    assert digest(Path(store.removeprefix("sqlite:///"))) == before  # the status view writes nothing
    with pytest.raises(SystemExit, match="is an experiment, not a sweep"):
        analysis_main(["curiosity", "--status"])
