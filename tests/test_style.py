"""Habits the code keeps: formatted, linted, type-checked, short functions, no pointers outside the repo."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

SOURCES = ["curiosity", "analysis", "benchmarks", "run.py", "tests"]
MAX_FUNCTION_LINES = 60


def run(*cmd):
    return subprocess.run([sys.executable, "-m", *cmd], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_lint_and_format():
    lint = run("ruff", "check", *SOURCES)
    assert lint.returncode == 0, lint.stdout[-4000:]
    fmt = run("ruff", "format", "--check", *SOURCES)
    assert fmt.returncode == 0, fmt.stdout[-4000:]


@pytest.mark.slow
def test_mypy_on_the_package_and_the_analysis():
    out = run("mypy")  # files and settings: pyproject.toml [tool.mypy]
    assert out.returncode == 0, out.stdout[-4000:]


def python_files(*sources: str) -> list[Path]:
    """The .py files of these folders and files (a file names itself: a glob under it finds nothing)."""
    paths = [ROOT / src for src in sources]
    return sorted(p for path in paths for p in ([path] if path.is_file() else path.glob("**/*.py")))


def test_no_function_outside_the_tests_is_longer_than_a_screen():
    files = python_files(*(src for src in SOURCES if src != "tests"))
    assert ROOT / "run.py" in files and ROOT / "curiosity" / "trainer.py" in files
    long = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long


def test_nothing_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    outside = b"../" + b"shared"  # the reference folder beside the checkout, which users do not have
    found = [f for f in files if (ROOT / f).is_file() and outside in (ROOT / f).read_bytes()]
    assert not found, found


def test_a_hung_test_fails_within_its_time_limit_naming_itself_with_its_stack(tmp_path):
    # The suite's own settings (pyproject.toml), with the limit cut from 5 minutes to 2 seconds.
    (tmp_path / "test_hang.py").write_text("import time\n\n\ndef test_waits_forever():\n    time.sleep(3600)\n")
    cmd = [sys.executable, "-m", "pytest", "-c", str(ROOT / "pyproject.toml"), "--rootdir", str(tmp_path), "-n", "0"]
    out = subprocess.run([*cmd, "-o", "timeout=2", "test_hang.py"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 1, out.stdout[-3000:]
    assert "Timeout (>2.0s)" in out.stdout and "time.sleep(3600)" in out.stdout  # the limit, and where it hung
    assert "FAILED test_hang.py::test_waits_forever" in out.stdout
