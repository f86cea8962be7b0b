"""The documentation site builds with `mkdocs build --strict` (a broken link or a page missing from
the nav fails), its run-schema tables list every name of curiosity/schema.py, the README stays a
five-minute read, and the recipes of docs/code.md work as written."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest

from curiosity import schema
from tests.conftest import PLUMBING, ROOT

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


RECIPE_FILE = re.compile(r"^`(?P<path>[\w/.]+\.(?:py|yaml))`:\n\n```\w+\n(?P<text>.*?)^```$", re.M | re.S)


def recipe_files(section: str) -> dict[str, str]:
    """The files a section of docs/code.md adds: each a backticked path, a colon, then its fenced block."""
    text = (ROOT / "docs" / "code.md").read_text()
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return {m["path"]: m["text"] for m in RECIPE_FILE.finditer(body)}


@pytest.mark.slow
def test_the_recipes_add_a_family_and_a_feature_space_in_three_files_each_which_train(tmp_path):
    family, space = recipe_files("Add an environment family"), recipe_files("Add a feature space")
    assert sorted(family) == [
        "conf/env/mountaincar.yaml",
        "curiosity/envs/mountaincar.py",
        "tests/envs/test_mountaincar.py",
    ]
    assert sorted(space) == ["conf/feat/rp.yaml", "curiosity/algo/features/rp.py", "tests/algo/features/test_rp.py"]
    copy = tmp_path / "repo"
    shutil.copytree(
        ROOT,
        copy,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "site", "__pycache__", "*.db", "*.egg-info", "*cache", "outputs", "multirun", "mlruns"
        ),
    )
    for path, text in {**family, **space}.items():
        assert not (copy / path).exists(), path  # three new files each, nothing edited
        (copy / path).write_text(text)
    env = {**os.environ, "PYTHONPATH": str(copy)}  # the copy's package, not this checkout's
    tests = ["tests/envs/test_mountaincar.py", "tests/algo/features/test_rp.py",
             "tests/test_style.py::test_every_module_has_its_test_file_or_says_where_it_is_tested"]  # fmt: skip
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", *tests],
                         cwd=copy, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0 and "4 passed" in out.stdout, out.stdout[-3000:] + out.stderr[-3000:]
    run = [sys.executable, "run.py", "env=mountaincar", "feat=rp", "scale=smoke", *PLUMBING, "scale.total_steps=128",
           "env_workers=0", "threads=1", "progress=false",
           f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}"]  # fmt: skip
    out = subprocess.run(run, cwd=copy, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    from mlflow import MlflowClient

    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    [run] = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    assert run.info.status == "FINISHED" and (run.data.tags["env_family"], run.data.tags["feat"]) == (
        "mountaincar",
        "rp",
    )
    assert run.data.tags["env"] == "MountainCar" and "loss/dynamics" in run.data.metrics
