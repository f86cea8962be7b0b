"""The benchmark scripts, loaded as modules."""

from __future__ import annotations

import importlib.util

from tests.conftest import ROOT


def load_script(name: str, monkeypatch):
    """A script of benchmarks/ as a module, with its folder on sys.path as when it runs (its siblings import)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
