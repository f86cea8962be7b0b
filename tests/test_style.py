"""Habits the code keeps: formatted, linted, type-checked, short functions, a test file named after each
module, no measurement in a comment, no pointers outside the repo."""

import ast
import io
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

from tests.conftest import ROOT

SOURCES = ["curiosity", "analysis", "benchmarks", "docs", "run.py", "tests"]
MAX_FUNCTION_LINES = 60
MAX_MODULE_LINES = 300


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
    assert ROOT / "run.py" in files and ROOT / "curiosity" / "run" / "trainer.py" in files
    long = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long


def test_no_module_outside_the_tests_is_longer_than_a_few_screens():
    files = python_files(*(src for src in SOURCES if src != "tests"))
    long = {str(p.relative_to(ROOT)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, long


# The modules whose tests are not in their own test file, and where they are instead.
TESTED_ELSEWHERE = {
    "run.py": "the entry point: every cli() run of the suite starts it (tests/conftest.py), its exit statuses "
    "in tests/study/test_validation.py, tests/run/test_errors.py and tests/run/test_store.py",
}


def module_tests(module: Path) -> Path:
    """Where a module's tests live: tests/ mirrors the package (curiosity/run/lease.py: tests/run/test_lease.py;
    a package's own __init__.py: tests/<package>/test_<package>.py; analysis/__main__.py: test_main.py)."""
    parts = list(module.relative_to(ROOT).with_suffix("").parts)
    if parts[0] == "curiosity":
        parts = parts[1:]
    if parts[-1] == "__init__":
        parts = parts[:-1]
        return ROOT.joinpath("tests", *parts, f"test_{parts[-1]}.py")
    name = "main" if parts[-1] == "__main__" else parts[-1]
    return ROOT.joinpath("tests", *parts[:-1], f"test_{name}.py")


def has_code(module: Path) -> bool:
    return any(isinstance(n, ast.FunctionDef | ast.ClassDef) for n in ast.parse(module.read_text()).body)


def test_every_module_has_its_test_file_or_says_where_it_is_tested():
    modules = [p for p in python_files("curiosity", "analysis", "benchmarks") if p.name != "__init__.py" or has_code(p)]
    assert ROOT / "curiosity" / "envs" / "__init__.py" in modules and ROOT / "curiosity" / "__init__.py" not in modules
    untested = [str(p.relative_to(ROOT)) for p in modules if not module_tests(p).exists()]
    untested += [name for name in TESTED_ELSEWHERE if not (ROOT / name).exists()]  # a listed module that is gone
    assert not untested, f"no test file (or entry in TESTED_ELSEWHERE) for {untested}"
    orphans = [str(t.relative_to(ROOT)) for t in (ROOT / "tests").glob("*/**/test_*.py")
               if t.parent.name not in ("e2e", "services") and t not in {module_tests(m) for m in modules}]  # fmt: skip
    assert not orphans, f"test files named after no module: {orphans}"


def test_the_layout_rule_maps_modules_to_their_test_files():
    assert module_tests(ROOT / "curiosity" / "run" / "lease.py") == ROOT / "tests" / "run" / "test_lease.py"
    assert module_tests(ROOT / "curiosity" / "schema.py") == ROOT / "tests" / "test_schema.py"
    assert module_tests(ROOT / "curiosity" / "algo" / "features" / "__init__.py") == (
        ROOT / "tests" / "algo" / "features" / "test_features.py"
    )
    assert module_tests(ROOT / "analysis" / "__main__.py") == ROOT / "tests" / "analysis" / "test_main.py"
    assert module_tests(ROOT / "benchmarks" / "roofline.py") == ROOT / "tests" / "benchmarks" / "test_roofline.py"


# A measurement lives in the data (benchmarks/results.jsonl) or the dated history (docs/measurements.md),
# never in a code comment, where it goes stale unseen: no date, no "1.4x faster", no speed.
MEASURED = re.compile(
    r"\b20\d\d-\d\d-\d\d\b"  # a date
    r"|\b\d+(\.\d+)?x\b[^.;\n]{0,40}?\b(faster|slower|quicker|speed-?up)\b"  # "1.4x (fp32) and 1.5x (bf16) faster"
    r"|\b(faster|slower|speed-?up) (of|by) \d"  # "a speed-up of 1.4"
    r"|\b\d+(\.\d+)? ?(SPS|steps/s)\b"  # a measured speed
)


def comments_and_docstrings(source: str) -> list[tuple[int, str]]:
    found = [(t.start[0], t.string) for t in tokenize.generate_tokens(io.StringIO(source).readline)
             if t.type == tokenize.COMMENT]  # fmt: skip
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                found.append((node.body[0].lineno, doc))
    return found


def test_no_measurement_in_a_code_comment():
    dated = [f"{path.relative_to(ROOT)}:{line}: {MEASURED.search(text).group(0)}"
             for path in python_files(*(src for src in SOURCES if src != "tests"))
             for line, text in comments_and_docstrings(path.read_text()) if MEASURED.search(text)]  # fmt: skip
    assert not dated, dated


def test_the_measurement_check_sees_one():
    source = '"""Fast."""\n\n\ndef f():\n    """1.10x faster on CPU."""\n    return 1  # measured 2026-12-15\n'
    assert [line for line, text in comments_and_docstrings(source) if MEASURED.search(text)] == [6, 5]
    found = ["1.4x (fp32) and 1.5x (bf16) faster on CPU", "a speed-up of 1.4 here", "runs at 431 SPS", "20 steps/s"]
    assert all(MEASURED.search(text) for text in found)
    assert not any(MEASURED.search(t) for t in ["a 3x3 grid of rooms", "at most 4x the memory", "steps per second"])


# Each layer of the package imports only the layers below it; the analysis reads runs through the schema alone.
LAYERS = ("base", "envs", "algo", "run", "study")
ANALYSIS_MAY_IMPORT = {"curiosity.schema", "curiosity.process"}


def layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] == "analysis":
        return "analysis"
    if len(parts) > 2 and parts[1] not in LAYERS:
        raise AssertionError(f"{module}: a folder of the package that is not a layer; add it to LAYERS")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else "base"


def allowed(module: str, imported: str) -> bool:
    mine, theirs = layer(module), layer(imported)
    if mine == "analysis":
        return theirs == "analysis" or imported in ANALYSIS_MAY_IMPORT
    return theirs != "analysis" and LAYERS.index(theirs) <= LAYERS.index(mine)


def imports_of(path: Path) -> set[str]:
    """The project modules a file imports, at any depth (function-level imports included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            # `from curiosity import process` imports the module curiosity.process
            names = [f"{node.module}.{a.name}" if (ROOT / node.module.replace(".", "/") / f"{a.name}.py").exists()
                     else node.module for a in node.names]  # fmt: skip
        found |= {n for n in names if n.split(".")[0] in ("curiosity", "analysis")}
    return found


def module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def test_each_layer_imports_only_the_layers_below_it():
    upward = [f"{module_name(path)} imports {imported}" for path in python_files("curiosity", "analysis")
              for imported in sorted(imports_of(path)) if not allowed(module_name(path), imported)]  # fmt: skip
    assert not upward, upward


def test_the_layer_check_refuses_an_upward_import():
    assert imports_of(ROOT / "run.py") >= {"curiosity.process", "curiosity.study.validation", "curiosity.run.trainer"}
    assert allowed("curiosity.run.trainer", "curiosity.algo.ppo") and allowed("curiosity.algo.ppo", "curiosity.envs")
    assert not allowed("curiosity.algo.ppo", "curiosity.run.tracker")  # the algorithm knows nothing of tracking
    assert not allowed("curiosity.run.trainer", "curiosity.study.cores")
    assert not allowed("curiosity.schema", "curiosity.algo.ppo")  # the base imports nothing above it
    assert not allowed("analysis.load", "curiosity.run.store") and allowed("analysis.load", "curiosity.schema")
    assert not allowed("curiosity.schema", "analysis.load")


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
