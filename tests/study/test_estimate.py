"""A dry run prices its grid: from finished runs of the same settings in the store, else the benchmark's
recorded runs (benchmarks/results.jsonl)."""

from __future__ import annotations

import json

import pytest
from mlflow import MlflowClient

from curiosity import process
from curiosity.study.estimate import (
    JobCost,
    Speed,
    benchmark_rows,
    grid_cost,
    job_cost,
    settings,
    table_speed,
)
from curiosity.study.validation import validate
from tests.conftest import cli


def _benchmark_run(when, device, cores, gpu, malloc, rows):
    """One line of benchmarks/results.jsonl as benchmarks/results.py records it."""
    settings = {
        "label": "Breakout",
        "num_envs": 128,
        "num_steps": 128,
        "epochs": 3,
        "minibatches": 8,
        "threads": cores,
        "workers": cores,
        "env_groups": 1,
        "device": device,
        "tf32": False,
        "malloc": malloc,
    }
    machine = {"cpu": "Some CPU", "cores": cores, "amx": True, "gpu": gpu, "torch": "2.13.0", "python": "3.11.7"}
    keys = ("feat", "precision", "e2e_sps", "env", "policy", "reward", "optimisation", "env_only_sps")
    parsed = []
    for values in rows:
        row = dict(zip(keys, values, strict=True))
        row["parts_s"] = {k: row.pop(k) for k in ("env", "policy", "reward", "optimisation")}
        parsed.append(row | {"ceiling_sps": 0.0, "ratio": 0.0, "peak_rss_mb": 0.0})
    command = "python benchmarks/throughput.py"
    return json.dumps({"when": when, "settings": settings, "machine": machine, "command": command, "note": "",
                       "rows": parsed, "extra": []})  # fmt: skip


RUNS = [
    _benchmark_run("2026-01-01 10:00", "cpu", 2, "none", None, [("rf", "fp32", 400, 10, 2, 4, 24, 1600),
                                                                ("idf", "fp32", 200, 10, 2, 4, 64, 2000)]),
    _benchmark_run("2026-01-02 10:00", "cuda", 16, "NVIDIA H100 80GB HBM3", None,
                   [("rf", "fp32", 5000, 2, 0.5, 0.2, 0.5, 8000)]),
    _benchmark_run("2026-01-03 10:00", "cpu", 2, "none", "retain", [("rf", "fp32", 500, 10, 2, 4, 16, 1500),
                                                                    ("rf", "bf16", 700, 10, 2, 4, 8, 2100)]),
]  # fmt: skip


@pytest.fixture
def results(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text("".join(line + "\n" for line in RUNS))
    return path


def test_the_benchmark_runs_are_read_with_their_settings(results):
    rows = benchmark_rows(results)
    assert [(r["feat"], r["device"], r["num_envs"], r["cores"], r["gpu"], r["malloc"]) for r in rows] == [
        ("rf", "cpu", 128, 2, "none", "system"), ("idf", "cpu", 128, 2, "none", "system"),
        ("rf", "cuda", 128, 16, "NVIDIA H100 80GB HBM3", "system"), ("rf", "cpu", 128, 2, "none", "retain"),
        ("rf", "cpu", 128, 2, "none", "retain"),
    ]  # fmt: skip
    assert rows[0]["parts_s"]["env"] == 10 and rows[0]["label"] == "Breakout" and rows[0]["e2e_sps"] == 400


def test_a_table_row_is_scaled_to_the_jobs_epochs(results):
    key = ("atari", "rf", "curiosity", "fp32", "128", "128", "3", "8")
    same = table_speed(key, gpu=False, path=results)
    assert same.sps == pytest.approx(400) and same.cores == 2 and "2026-01-01 10:00: Breakout" in same.source
    # 6 epochs: optimisation 24 s -> 48 s a rollout, the other parts stay (16 s): 16384 / 64 s = 256 steps/s
    # at the ceiling, times the row's measured 400 / 409.6 end to end.
    doubled = table_speed(key[:6] + ("6", "8"), gpu=False, path=results)
    assert doubled.sps == pytest.approx(256 * 400 / 409.6) and "scaled from 3 to 6 epochs" in doubled.source
    gpu = table_speed(key, gpu=True, path=results)
    assert gpu.sps == pytest.approx(5000) and "NVIDIA H100" in gpu.source
    assert table_speed(("atari", "idf", "curiosity", "fp32", "128", "128", "3", "8"), gpu=True, path=results) is None
    assert table_speed(("atari", "vae", "curiosity", "fp32", "128", "128", "3", "8"), gpu=False, path=results) is None
    random = table_speed(("atari", "none", "random", "fp32", "128", "128", "3", "8"), gpu=False, path=results)
    # The median of the newest run's env-only speeds (1500, 2100): stepping envs needs no allocator's rows.
    assert random.sps == pytest.approx(1800) and "2026-01-03" in random.source
    other = table_speed(("maze", "rf", "curiosity", "fp32", "128", "128", "3", "8"), gpu=False, path=results)
    assert "no maze row: a Breakout one" in other.source


def test_a_table_row_of_this_processs_allocator_is_preferred(results):
    key = ("atari", "rf", "curiosity", "fp32", "128", "128", "3", "8")
    kept = table_speed(key, False, "retain", path=results)  # the newer row, measured with the kept heap
    assert kept.sps == pytest.approx(500) and "2026-01-03" in kept.source and "malloc" not in kept.source
    assert table_speed(key, False, "system", path=results).sps == pytest.approx(400)
    idf = table_speed(("atari", "idf") + key[2:], False, "retain", path=results)  # no retain row: says so
    assert idf.sps == pytest.approx(200) and idf.source.endswith("measured with malloc system, not retain")


def test_grid_cost_counts_core_hours_and_gpu_hours():
    cpu, gpu = Speed(250.0, 2, "here"), Speed(5000.0, 0, "there")
    costs = [JobCost(9_000_000, cpu, gpu), JobCost(9_000_000, cpu, None), JobCost(0, cpu, gpu)]
    lines = grid_cost(costs, cores=4, jobs=5)
    assert lines[0] == "estimate: 5 jobs (3 distinct runs), 1 finished, 2 to train: 18,000,000 agent steps"
    # 18e6 steps / 250 steps/s on 2 cores = 40 core-hours: 10 h on 4 cores.
    assert lines[1] == "estimate: this machine: 10.0 h on its 4 cores (40.0 core-hours)"
    assert lines[2] == "  2 runs at 250 steps/s a job, from here"
    assert lines[3] == "estimate: per GPU: 0.5 GPU-hours"  # 9e6 / 5000 / 3600
    assert lines[4:] == ["  1 run at 5,000 steps/s a job, from there",
                         "  1 run not counted: no throughput measured for their settings"]  # fmt: skip
    assert grid_cost([JobCost(0, None, None)], cores=2) == ["estimate: 1 job, 1 finished, 0 to train: 0 agent steps"]


def test_a_run_on_several_ranks_is_priced_at_its_shares_speed_on_each():
    cpu = Speed(250.0, 2, "here")
    lines = grid_cost([JobCost(36_000_000, cpu, None, ranks=4)], cores=2)
    # The same core-hours (36e6 / 250 / 3600 x 2 cores = 80), in a quarter of one job's wall time: 40 h / 4.
    assert lines[1] == "estimate: this machine: 40.0 h on its 2 cores (80.0 core-hours)"
    assert lines[3] == "  1 run on 4 ranks (2 cores each): about 10.0 h a run"
    assert JobCost.from_dict(JobCost(1, cpu, None, ranks=4).to_dict()).ranks == 4
    assert JobCost.from_dict({"steps": 1, "cpu": None, "gpu": None}).ranks == 1  # outcomes from before ranks


def _run(client, experiment_id, cfg, sps, status="FINISHED", hardware="cpu", key=None, cores="2", malloc=None,
         **params):  # fmt: skip
    """A run as the trainer records one, written through MLflow's public client."""
    family, feat, agent, *values = settings(cfg)
    tags = {"env_family": family, "feat": feat, "agent": agent, "cores": cores}
    tags |= ({"hardware": hardware} if hardware else {}) | ({"malloc": malloc} if malloc else {})
    run = client.create_run(experiment_id, tags=tags | ({"run_key": key} if key else {}))
    logged = dict(zip(("precision", "scale.num_envs", "scale.num_steps", "agent.update_epochs",
                       "agent.num_minibatches"), values, strict=True)) | params  # fmt: skip
    for name, value in logged.items():
        client.log_param(run.info.run_id, name, value)
    for i, value in enumerate(sps):
        client.log_metric(run.info.run_id, "perf/sps", value, step=(i + 1) * 4096)
    client.set_terminated(run.info.run_id, status)


def test_finished_runs_of_the_same_settings_price_a_job(store, compose_cfg, monkeypatch):
    monkeypatch.setattr(process, "MALLOC", "system")  # glibc's heap, whatever CURIOSITY_MALLOC says here
    uri = store
    cfg = validate(compose_cfg(["scale=laptop", "feat=rf", f"tracking.uri={uri}"]))
    client = MlflowClient(uri)
    exp = client.create_experiment("curiosity")
    _run(client, exp, cfg, [9999, 10], cores="1")  # an older run on another core count: the newest's count wins
    _run(client, exp, cfg, [9999, 100, 300])  # 150 (harmonic mean): the first update (set-up) is left out
    _run(client, exp, cfg, [9999, 300], malloc="system")  # from before the tag, or with it: the same heap
    _run(client, exp, cfg, [9999, 9000], malloc="retain")  # another allocator than this process's
    _run(client, exp, cfg, [9999, 1], **{"scale.num_envs": "999"})  # other settings
    _run(client, exp, cfg, [9999, 1], status="FAILED")
    _run(client, exp, cfg, [9999, 5000], hardware="NVIDIA H100 80GB HBM3")
    _run(client, exp, cfg, [9999, 7], hardware=None)  # from before the tag: where it trained is unknown
    _run(client, exp, cfg, [9999, 100, 100], status="KILLED", key="abc")  # resumable, 3 x 4096 steps logged
    cost = job_cost(cfg, uri, "abc", "resumable")
    assert cost.steps == cfg.scale.total_steps - 3 * 4096
    assert cost.cpu.sps == pytest.approx(225) and cost.cpu.cores == 2  # the median of 150 and 300
    assert cost.cpu.source == "2 finished runs of these settings in the store (cpu, 2 cores, malloc system)"
    assert cost.gpu.sps == pytest.approx(5000) and "NVIDIA H100" in cost.gpu.source
    assert job_cost(cfg, uri, "abc", "finished").steps == 0
    monkeypatch.setattr(process, "MALLOC", "retain")  # a process with the kept heap: its own run prices it
    assert job_cost(cfg, uri, "abc", "new").cpu.sps == pytest.approx(9000)
    # Another feat has no finished runs here: the benchmark's table prices it.
    idf = validate(compose_cfg(["scale=laptop", "feat=idf", f"tracking.uri={uri}"]))
    assert job_cost(idf, uri, "x", "new").cpu.source.startswith("benchmarks/results.jsonl")


def test_a_single_dry_run_prints_its_cost_and_creates_nothing(tmp_path, empty_store):
    out = cli(["dry_run=true", "scale=smoke"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[1].startswith("estimate: 1 job, 0 finished, 1 to train: ")
    assert lines[2].startswith("estimate: this machine: ") and "from benchmarks/results.jsonl" in lines[3]
    assert not (tmp_path / "mlflow.db").exists()
