"""benchmarks/distributed.py: the same run at 1 and 2 ranks, its collectives timed, and its table recorded apart
from the throughput rows that dry runs price from."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.benchmarks.scripts import load_script
from tests.conftest import ROOT


@pytest.mark.slow
def test_two_ranks_spend_time_in_collectives_and_one_rank_none():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "distributed.py"), "--quick"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line.split("|")[1:-1] for line in out.stdout.splitlines() if line.startswith("| ") and "ranks" not in line]
    (one, two) = [[cell.strip() for cell in row] for row in rows]
    assert one[:2] == ["1", "4"] and one[5] == "0.000"
    assert two[:2] == ["2", "2"] and float(two[5]) > 0 and float(two[3]) > 0


def test_a_distributed_entry_renders_its_own_table_and_is_no_speed_for_dry_runs(monkeypatch, tmp_path):
    results = load_script("results", monkeypatch)
    from curiosity.study.estimate import benchmark_rows

    row = {"ranks": 2, "envs_per_rank": 8, "threads_per_rank": 1, "sps": 300.0, "update_s": 6.8, "comm_s": 0.4,
           "comm_share": 0.06}  # fmt: skip
    settings = {"game": "Breakout", "feat": "rf", "num_envs": 16, "num_steps": 128, "epochs": 3, "minibatches": 4}
    entry = {"benchmark": "distributed", "when": "2026-12-22 08:00", "note": "", "command": "python ...",
             "settings": settings, "machine": {"cpu": "x", "cores": 2, "torch": "2.13"}, "rows": [row]}  # fmt: skip
    text = results.section(entry)
    assert "one run on 1 to N ranks: Breakout, rf, 16 envs x 128 steps" in text
    assert "| 2 | 8 | 1 | 300 | 6.80 | 0.400 | 6.0% |" in text
    data = tmp_path / "results.jsonl"
    data.write_text(__import__("json").dumps(entry) + "\n")
    assert benchmark_rows(data) == []


def test_the_nccl_case_asks_for_a_gpu_per_rank_and_the_gpu_check_runs_it_with_two():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "distributed.py"), "--device", "cuda",
                          "--ranks", "1,64"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode != 0 and "64 ranks need 64 GPUs, this machine has" in out.stderr
    check = (ROOT / "benchmarks" / "gpu_check.sh").read_text()
    assert "benchmarks/distributed.py --device cuda --ranks 1,2" in check and '"${gpus:-0}" -ge 2' in check
