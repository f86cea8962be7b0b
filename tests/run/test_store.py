"""curiosity/run/store.py: a store that is down at launch starts nothing."""

from __future__ import annotations

import re

import pytest

from tests.conftest import cli

pytestmark = pytest.mark.slow


def test_a_store_that_is_down_at_launch_starts_nothing_and_exits_75(tmp_path, outage):
    _, args, spool = outage  # the server is never started
    out = cli(args, cwd=tmp_path, timeout=120)
    assert out.returncode == 75, out.stderr[-3000:]
    message = r"the tracking store http://127.0.0.1:\d+ is unreachable .*nothing was started"
    assert re.search(message, out.stdout + out.stderr)
    assert not spool.exists()
