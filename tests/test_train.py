"""End to end: every feat trains into MLflow; runs are deterministic; kill -9 and resume; finished runs are skipped."""

import os
import signal
import time

import pytest
from mlflow import MlflowClient

from curiosity.malloc import CHOICES
from curiosity.tracking import prepare_experiment
from curiosity.trainer import train
from curiosity.validation import validate
from tests.conftest import cli

pytestmark = pytest.mark.slow

EXPECTED_TAGS = {"env", "env_family", "feat", "agent", "scale", "seed", "run_key", "git_sha", "checkpoint", "malloc"}
EXPECTED_METRICS = {
    "ext/episodes",
    "int/reward_mean",
    "int/reward_std",
    "int/norm_std",
    "feat/variance",
    "loss/policy",
    "loss/value",
    "loss/entropy",
    "loss/aux",
    "loss/dynamics",
    "loss/total",
    "ppo/approx_kl",
    "ppo/clipfrac",
    "ppo/explained_variance",
    "perf/sps",
}


def runs(uri, experiment="curiosity"):
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    return client, (client.search_runs([exp.experiment_id]) if exp else [])


@pytest.mark.parametrize("feat", ["rf", "idf", "vae", "pixels"])
def test_each_feat_trains_into_mlflow(tmp_path, store, feat):
    out = cli([f"feat={feat}", "scale=smoke", "env.game=Pong", "seed=3"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    client, found = runs(store)
    assert len(found) == 1
    run = found[0]
    assert run.info.status == "FINISHED"
    assert EXPECTED_TAGS <= set(run.data.tags)
    assert (run.data.tags["env"], run.data.tags["feat"], run.data.tags["seed"]) == ("Pong", feat, "3")
    assert len(run.data.tags["run_key"]) == 16
    assert run.data.tags["malloc"] in CHOICES
    assert EXPECTED_METRICS <= set(run.data.metrics)
    assert [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")] == [128, 256]
    assert run.data.params["feat.kind"] == feat and run.data.params["scale.num_envs"] == "8"
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"config.yaml", "curves", "checkpoints"} <= artifacts
    # The newest checkpoint and the one before it (the fallback); older ones are deleted.
    kept = [run.data.tags["checkpoint_previous"], run.data.tags["checkpoint"]]
    assert [a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")] == kept
    curve = client.download_artifacts(run.info.run_id, "curves/curve.csv", str(tmp_path))
    lines = open(curve).read().splitlines()
    assert lines[0].startswith("update,step,frames,time_s") and len(lines) == 3
    if feat == "rf":
        assert run.data.metrics["loss/aux"] == 0.0


def smoke_cfg(compose_cfg, *extra):
    return validate(compose_cfg(["scale=smoke", "env_workers=0", "threads=1", *extra]))


def curve_of(client, run_id, keys):
    return {k: [(m.step, m.value) for m in client.get_metric_history(run_id, k)] for k in keys}


def test_same_seed_same_first_updates(compose_cfg, store):
    keys = sorted(EXPECTED_METRICS - {"perf/sps"})
    assert train(smoke_cfg(compose_cfg, "feat=idf", "tracking.experiment=a")) == "finished"
    assert train(smoke_cfg(compose_cfg, "feat=idf", "tracking.experiment=b")) == "finished"
    assert train(smoke_cfg(compose_cfg, "feat=idf", "tracking.experiment=c", "seed=1")) == "finished"
    (client, [a]), (_, [b]), (_, [c]) = runs(store, "a"), runs(store, "b"), runs(store, "c")
    curve_a, curve_b = curve_of(client, a.info.run_id, keys), curve_of(client, b.info.run_id, keys)
    assert curve_a == curve_b
    assert curve_a != curve_of(client, c.info.run_id, keys)


# Two smoke updates of Breakout, seed 0, one thread, in-process envs: the numbers this code gave when
# it was pinned (and gave before the trainer and data-contract refactors). A change that moves them
# changes results: if that is intended, say so in the commit and re-pin.
PINNED = {
    "idf": {
        "int/reward_mean": [0.393344521522522, 0.11506715416908264],
        "loss/total": [1.5561492691437404, 1.41072379052639],
        "loss/aux": [1.17098930478096, 1.2657738824685414],
        "loss/dynamics": [0.17598474926004806, 0.09452723587552707],
        "ppo/approx_kl": [0.009678506903583609, 0.012571105953611958],
        "ppo/adv_mean": [1.3944672346115112, 0.44857022166252136],
        "feat/variance": [0.05355800266821799, 0.04408872341065363],
    },
    "rf": {
        "int/reward_mean": [0.47000718116760254, 0.12837602198123932],
        "loss/total": [0.44500559692581493, 0.13449316223462424],
        "loss/aux": [0.0, 0.0],
        "loss/dynamics": [0.20164959381024042, 0.0991671356993417],
        "ppo/approx_kl": [0.011742689360593195, 0.007178238642761496],
        "ppo/adv_mean": [1.468202829360962, 0.31763675808906555],
        "feat/variance": [0.061745338008045374, 0.050992388793799796],
    },
}


@pytest.mark.parametrize("feat", sorted(PINNED))
def test_a_short_run_reproduces_its_pinned_curve(compose_cfg, store, feat):
    assert train(smoke_cfg(compose_cfg, f"feat={feat}", "video.enabled=false")) == "finished"
    client, [run] = runs(store)
    for key, pinned in PINNED[feat].items():
        got = [m.value for m in client.get_metric_history(run.info.run_id, key)]
        assert got == pytest.approx(pinned, rel=1e-5, abs=1e-9), key


def test_tf32_is_off_unless_asked(compose_cfg, store):
    import torch

    # PyTorch's own default lets cuDNN convolutions use TF32; a run must not inherit it.
    torch.backends.cudnn.conv.fp32_precision = "tf32"
    assert train(smoke_cfg(compose_cfg, "video.enabled=false")) == "finished"
    assert (torch.backends.cudnn.conv.fp32_precision, torch.backends.cuda.matmul.fp32_precision) == ("ieee", "ieee")
    assert train(smoke_cfg(compose_cfg, "video.enabled=false", "tf32=true")) == "finished"
    assert (torch.backends.cudnn.conv.fp32_precision, torch.backends.cuda.matmul.fp32_precision) == ("tf32", "tf32")
    client, found = runs(store)
    assert len({r.data.tags["run_key"] for r in found}) == 2  # a TF32 run is another experiment
    torch.backends.cudnn.conv.fp32_precision = torch.backends.cuda.matmul.fp32_precision = "ieee"


def test_bf16_on_a_cpu_without_bf16_kernels_warns(compose_cfg, store, caplog):
    import torch

    # Where oneDNN has no bf16 kernels (AVX2 CPUs), bf16 convolutions take a slow path: say so, then train as asked.
    without = not torch.ops.mkldnn._is_mkldnn_bf16_supported()
    with caplog.at_level("WARNING", logger="curiosity.trainer"):
        assert train(smoke_cfg(compose_cfg, "video.enabled=false", "precision=bf16")) == "finished"
    assert ("precision=bf16 on a CPU without bf16 kernels" in caplog.text) == without
    caplog.clear()
    with caplog.at_level("WARNING", logger="curiosity.trainer"):
        assert train(smoke_cfg(compose_cfg, "video.enabled=false")) == "finished"
    assert "precision=bf16" not in caplog.text


def test_finished_run_is_not_trained_again(compose_cfg, store, caplog):
    cfg = smoke_cfg(compose_cfg)
    assert train(cfg) == "finished"
    assert train(cfg) == "already finished"
    client, found = runs(store)
    assert len(found) == 1 and found[0].info.status == "FINISHED"


def test_kill_9_then_rerun_resumes_with_continuous_metric_steps(tmp_path, store):
    # 12 updates; env workers, which the killed trainer leaves behind
    args = ["scale=smoke", "scale.total_steps=1536", "checkpoint_minutes=0", "progress=false", "env_workers=2"]
    prepare_experiment(store, "curiosity")  # so that this test's polling client never races the migrations
    proc = cli(args, cwd=tmp_path, background=True)
    client = MlflowClient(store)
    deadline = time.time() + 240
    killed_at = None
    while time.time() < deadline and proc.poll() is None:
        exp = client.get_experiment_by_name("curiosity")
        found = client.search_runs([exp.experiment_id]) if exp else []
        tag = found[0].data.tags.get("checkpoint", "") if found else ""
        if tag and int(tag[-10:-3]) >= 3:
            os.kill(proc.pid, signal.SIGKILL)
            killed_at = int(tag[-10:-3])
            break
        time.sleep(0.2)
    proc.wait(timeout=30)
    assert killed_at is not None, "the run finished before it could be killed"
    (run,) = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    assert run.info.status == "RUNNING"  # died without a chance to say so
    partial = [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")]
    assert partial and partial[-1] < 1536

    out = cli(args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "resumed from update" in out.stderr + out.stdout
    (after,) = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    assert after.info.run_id == run.info.run_id and after.info.status == "FINISHED"
    for key in ("perf/sps", "int/reward_mean", "loss/total"):
        steps = [m.step for m in client.get_metric_history(run.info.run_id, key)]
        assert sorted(steps) == [128 * k for k in range(1, 13)], key  # none missing, none twice
    assert len(client.list_artifacts(run.info.run_id, "checkpoints")) == 2  # the newest and its fallback

    again = cli(args, cwd=tmp_path)
    assert again.returncode == 0 and "already finished" in again.stderr + again.stdout
    assert len(client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])) == 1


def test_video_artifact(tmp_path, store):
    out = cli(["scale=smoke", "video.enabled=true", "video.max_steps=50"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    client, [run] = runs(store)
    [video] = client.list_artifacts(run.info.run_id, "video")
    assert video.path == "video/agent.mp4" and video.file_size > 1000
