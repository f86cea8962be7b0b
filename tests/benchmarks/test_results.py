"""benchmarks/results.py: the benchmarks record where dry runs read, and RESULTS.md is generated from it."""

from __future__ import annotations

from curiosity.study.estimate import BENCHMARK_DATA, benchmark_rows
from tests.conftest import ROOT


def test_results_md_is_generated_from_the_data_the_estimate_reads(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import results as recorded

    assert recorded.DATA == BENCHMARK_DATA  # what the benchmarks record is what dry runs read
    assert (ROOT / "benchmarks" / "RESULTS.md").read_text() == recorded.render(recorded.entries())  # not by hand
    speeds = [run for run in recorded.entries() if run.get("benchmark", "throughput") == "throughput"]
    assert len(benchmark_rows()) == sum(len(run["rows"]) for run in speeds) > 0  # not distributed.py's rank rows
