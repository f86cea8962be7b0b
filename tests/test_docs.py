"""The documentation site builds with `mkdocs build --strict` (a broken link or a page missing from
the nav fails), its run-schema tables list every name of curiosity/schema.py, and the README stays
a five-minute read."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

from curiosity import schema
from tests.conftest import ROOT

README_MAX_LINES = 200


def build(root, out) -> subprocess.CompletedProcess:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # Material's banner about its successor
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(root / "mkdocs.yml"), "-d", str(out)]
    return subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_the_site_builds_strict_with_the_schema_tables_generated(tmp_path):
    out = build(ROOT, tmp_path / "site")
    assert out.returncode == 0, out.stderr[-3000:]
    page = (tmp_path / "site" / "schema" / "index.html").read_text()
    assert "schema:" not in page  # every placeholder replaced
    names = [schema.RUN_KEY_TAG, schema.LEASE_EXPIRES_TAG, *schema.LEARN_METRICS, schema.PERF_SPS,
             schema.EXT_RETURN_MEAN, schema.env_metric(schema.VISITED_ROOMS), schema.CURVE_ARTIFACT]  # fmt: skip
    missing = [name for name in names if f"<code>{name}</code>" not in page]
    assert not missing, missing


def test_a_broken_link_fails_the_build(tmp_path):
    copy = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", copy / "docs")
    shutil.copy(ROOT / "mkdocs.yml", copy / "mkdocs.yml")
    shutil.copytree(ROOT / "curiosity", copy / "curiosity")  # the hook reads curiosity/schema.py
    with open(copy / "docs" / "tests.md", "a") as page:
        page.write("\nSee [the missing page](no-such-page.md).\n")
    out = build(copy, tmp_path / "site")
    assert out.returncode != 0 and "no-such-page.md" in out.stderr


def test_the_readme_is_a_five_minute_read():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, len(lines)
    for path in ("docs/analysis.md", "docs/operations.md", "docs/tests.md", "docs/schema.md"):
        assert f"]({path})" in "\n".join(lines), path  # the README links the pages
