"""End to end: every feat trains into MLflow; runs are deterministic; kill -9 and resume; finished runs are skipped.

Each run is trained once per module and read by every test that needs it (the `pinned`, `trained`
and `cli_run` fixtures); the pinned curves are in the fast tier (`pytest -m "not slow"`).
"""

import logging
import os
import pickletools
import re
import signal
import time
import zipfile

import pytest
import torch
from mlflow import MlflowClient

from curiosity.malloc import CHOICES
from curiosity.run.store import prepare_experiment
from curiosity.run.trainer import train
from curiosity.schema import PARENT_RUN_ENV
from curiosity.study.validation import validate
from tests.conftest import PLUMBING, PLUMBING_ENVS, cli, compose_config, copy_of_new_store, unnamed_metrics

pytestmark = pytest.mark.xdist_group("train")  # the module's fixtures train once, on one worker
slow = pytest.mark.slow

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


FEATS = ["rf", "idf", "vae", "pixels"]


def smoke_cfg(compose_cfg, *extra):
    return validate(compose_cfg(["scale=smoke", "env_workers=0", "threads=1", *extra]))


def curve_of(client, run_id, keys):
    return {k: [(m.step, m.value) for m in client.get_metric_history(run_id, k)] for k in keys}


def precision_modes():
    import torch

    return torch.backends.cudnn.conv.fp32_precision, torch.backends.cuda.matmul.fp32_precision


class Warnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.lines = []

    def emit(self, record):
        self.lines.append(record.getMessage())


def train_in_store(uri, feats, seen, *extra):
    """Each feat's smoke run (Breakout, seed 0, one thread) into the store at `uri`, in-process.

    Before each run TF32 is switched on, as PyTorch's own default does for cuDNN convolutions: the
    modes after the run, and the trainer's warnings during it, go into `seen` for the precision tests.
    """
    import torch

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MLFLOW_TRACKING_URI", uri)
        for feat in feats:
            warnings = Warnings()
            logging.getLogger("curiosity.run.trainer").addHandler(warnings)
            torch.backends.cudnn.conv.fp32_precision = "tf32"
            try:
                assert train(smoke_cfg(compose_config, f"feat={feat}", "video.enabled=false", *extra)) == "finished"
                seen[feat] = {"modes": precision_modes(), "warnings": warnings.lines}
            finally:
                logging.getLogger("curiosity.run.trainer").removeHandler(warnings)
                torch.backends.cudnn.conv.fp32_precision = torch.backends.cuda.matmul.fp32_precision = "ieee"
    _, found = runs(uri)
    return uri, {r.data.tags["feat"]: r for r in found}, seen


@pytest.fixture(scope="module")
def pinned(tmp_path_factory, new_store_file):
    """The pinned configs (rf, idf) trained once into one store: (its URI, {feat: run}, {feat: what it saw})."""
    return train_in_store(copy_of_new_store(new_store_file, tmp_path_factory.mktemp("trained")), ["rf", "idf"], {})


@pytest.fixture(scope="module")
def trained(pinned):
    """Every feat's smoke run in the pinned runs' store: vae and pixels (one PPO epoch of two minibatches) join
    rf and idf."""
    uri, _, seen = pinned
    return train_in_store(uri, ["vae", "pixels"], dict(seen), *PLUMBING)


def assert_a_finished_smoke_run(client, run, env, feat, seed, tmp_path, num_envs=8):
    assert run.info.status == "FINISHED"
    assert EXPECTED_TAGS <= set(run.data.tags)
    assert (run.data.tags["env"], run.data.tags["feat"], run.data.tags["seed"]) == (env, feat, str(seed))
    assert len(run.data.tags["run_key"]) == 16
    assert run.data.tags["malloc"] in CHOICES
    assert EXPECTED_METRICS <= set(run.data.metrics)
    assert not unnamed_metrics(run)  # every metric is one the schema names: no env/env
    assert [m.step for m in client.get_metric_history(run.info.run_id, "perf/sps")] == [128, 256]
    assert run.data.params["feat.kind"] == feat and run.data.params["scale.num_envs"] == str(num_envs)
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


@slow
@pytest.mark.parametrize("feat", FEATS)
def test_each_feat_trains_into_mlflow(trained, feat, tmp_path):
    uri, by_feat, _ = trained
    client, found = runs(uri)
    assert len(found) == len(FEATS)  # one run each
    num_envs = 8 if feat in ("rf", "idf") else PLUMBING_ENVS  # the pinned runs at scale=smoke, the others PLUMBING
    assert_a_finished_smoke_run(client, by_feat[feat], "Breakout", feat, 0, tmp_path, num_envs)


@slow
def test_a_checkpoint_names_no_module_of_the_package_so_moving_one_never_breaks_loading(trained, tmp_path):
    # torch.load(weights_only=True) refuses classes outside torch's allow-list; and a pickle that named
    # curiosity.<module>.<class> would stop loading when that module moved (as the layout of curiosity/
    # did). A checkpoint holds tensors, numbers, strings and containers only.
    uri, by_feat, _ = trained
    client = MlflowClient(uri)
    run = by_feat["idf"]
    path = client.download_artifacts(run.info.run_id, run.data.tags["checkpoint"], str(tmp_path))
    with zipfile.ZipFile(path) as archive:
        data = archive.read(next(n for n in archive.namelist() if n.endswith("data.pkl")))
    modules, strings = set(), []
    for op, arg, _ in pickletools.genops(data):
        if op.name == "GLOBAL":  # "module name"
            modules.add(arg.split(" ")[0])
        elif op.name == "STACK_GLOBAL":  # the module and the name were the last two strings pushed
            modules.add(strings[-2])
        elif isinstance(arg, str):
            strings.append(arg)
    assert "torch._utils" in modules  # the check sees the classes a checkpoint does name (tensors)
    assert not {m for m in modules if m.split(".")[0] == "curiosity"}, modules
    state = torch.load(path, map_location="cpu", weights_only=True)
    assert state["run_id"] == run.info.run_id and {"agent", "optimizer", "reward_norm", "curve"} <= set(state)


@slow
def test_finished_run_is_not_trained_again(trained, compose_cfg, monkeypatch):
    uri, by_feat, _ = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    assert train(smoke_cfg(compose_cfg, "feat=idf", "video.enabled=false")) == "already finished"
    client, found = runs(uri)
    assert len(found) == len(FEATS) and all(r.info.status == "FINISHED" for r in found)
    history = client.get_metric_history(by_feat["idf"].info.run_id, "perf/sps")
    assert [m.step for m in history] == [128, 256]  # nothing logged by the second call


# -- a single run through the CLI ---------------------------------------------------------------------------

LEFT_OVER_PARENT = "0123456789abcdef0123456789abcdef"  # e.g. exported by a sweep earlier in this shell


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, new_store_file):
    """`python run.py feat=rf scale=smoke env.game=Pong seed=3` with a video, as a user runs it, from a shell
    that still holds a sweep's parent run id: (its output, the store's URI, the run)."""
    tmp = tmp_path_factory.mktemp("cli")
    uri = copy_of_new_store(new_store_file, tmp)
    command = ["feat=rf", "scale=smoke", "env.game=Pong", "seed=3", "video.enabled=true", "video.max_steps=50"]
    out = cli(command, cwd=tmp, env={**os.environ, "MLFLOW_TRACKING_URI": uri, PARENT_RUN_ENV: LEFT_OVER_PARENT})
    _, found = runs(uri)
    return out, uri, found


@slow
def test_a_single_run_through_the_cli_trains_into_mlflow(cli_run, tmp_path):
    out, uri, found = cli_run
    assert out.returncode == 0, out.stderr[-3000:]
    [run] = found
    assert_a_finished_smoke_run(MlflowClient(uri), run, "Pong", "rf", 3, tmp_path)
    # The runs table itself: MLflow 3's UI would open a new browser on the experiment's GenAI page.
    page = f"http://127.0.0.1:5000/#/experiments/{run.info.experiment_id}/runs"
    assert f"dashboard: mlflow ui --backend-store-uri {uri}, then open {page}" in out.stdout + out.stderr
    # The last line: what was trained, how well, for how long, and the run's own page.
    stream = out.stdout if "dashboard:" in out.stdout else out.stderr  # where the run logs
    last = [line for line in stream.splitlines() if "][curiosity." in line][-1]
    assert "ext/return_mean" not in run.data.metrics  # Pong's smoke run ends no episode (see finished_line's test)
    score = "no episode finished"
    assert re.search(rf"finished Pong-rf-s3 \(run {run.info.run_id}\): {re.escape(score)}, 0:\d\d:\d\d of training; "
                     rf"dashboard: .*{re.escape(page)}/{run.info.run_id}$", last), last  # fmt: skip
    # Given through MLFLOW_TRACKING_URI, not tracking.uri: the param records the store used all the same.
    assert run.data.params["tracking.uri"] == uri
    assert not {"lease", "lease_expires"} & set(run.data.tags)  # released together


@slow
def test_video_artifact(cli_run, trained):
    _, uri, [run] = cli_run
    [video] = MlflowClient(uri).list_artifacts(run.info.run_id, "video")
    assert video.path == "video/agent.mp4" and video.file_size > 1000
    uri, by_feat, _ = trained  # video.enabled=false records none
    assert not any(MlflowClient(uri).list_artifacts(r.info.run_id, "video") for r in by_feat.values())


@slow
def test_single_run_ignores_a_parent_left_over_from_an_earlier_sweep(cli_run):
    _, _, found = cli_run
    assert [r.data.tags.get("is_sweep") for r in found] == [None]  # no parent run was made or joined
    assert "mlflow.parentRunId" not in found[0].data.tags and found[0].info.status == "FINISHED"


# -- pinned curves, determinism, precision --------------------------------------------------------------------

# Two smoke updates of Breakout, seed 0, one thread, in-process envs: the numbers this code gave when
# it was pinned (and gave before the trainer and data-contract refactors). A change that moves them
# changes results: if that is intended, say so in the commit and re-pin. Re-pinned when Atari moved to
# ale-py's vector env (its frames differ, docs/authors-code.md); env.backend=python still gives the
# earlier pins (idf int/reward_mean 0.393344521522522, 0.11506715416908264) within 5e-6. Re-pinned when
# scale=smoke went from 8 minibatches to 4 (so that it runs on 2 ranks): the first update's reward, taken
# before any minibatch, is unchanged; with agent.num_minibatches=8 this code still gives the earlier pins.
PINNED = {
    "idf": {
        "int/reward_mean": [0.4762570858001709, 0.1375550776720047],
        "loss/total": [1.8063102463881175, 1.4934778263171513],
        "loss/aux": [1.2543446222941081, 1.319071610768636],
        "loss/dynamics": [0.23986941451827684, 0.11166681721806526],
        "ppo/approx_kl": [0.006990127483732696, 0.00472097738747899],
        "ppo/adv_mean": [1.5017192363739014, 0.5653372406959534],
        "feat/variance": [0.047769859481313987, 0.036956795458290545],
    },
    "rf": {
        "int/reward_mean": [0.6209968328475952, 0.17687556147575378],
        "loss/total": [0.6232572173078855, 0.1762337169299523],
        "loss/aux": [0.0, 0.0],
        "loss/dynamics": [0.29693137605985004, 0.14012473138670126],
        "ppo/approx_kl": [0.007297193655783518, 0.005324423070609781],
        "ppo/adv_mean": [1.5204230546951294, 0.37319499254226685],
        "feat/variance": [0.058357810744364594, 0.04592283174538968],
    },
}


@pytest.mark.parametrize("feat", sorted(PINNED))
def test_a_short_run_reproduces_its_pinned_curve(pinned, feat):
    uri, by_feat, _ = pinned
    client = MlflowClient(uri)
    for key, values in PINNED[feat].items():
        got = [m.value for m in client.get_metric_history(by_feat[feat].info.run_id, key)]
        assert got == pytest.approx(values, rel=1e-5, abs=1e-9), key


@slow
def test_same_seed_same_first_updates(trained, compose_cfg, store):
    uri, by_feat, _ = trained
    keys = sorted(EXPECTED_METRICS - {"perf/sps"})
    assert train(smoke_cfg(compose_cfg, "feat=idf", "video.enabled=false")) == "finished"  # the pinned idf again
    assert train(smoke_cfg(compose_cfg, "feat=idf", "video.enabled=false", "seed=1")) == "finished"
    client, found = runs(store)
    again, other = sorted(found, key=lambda r: r.data.tags["seed"])
    first = curve_of(MlflowClient(uri), by_feat["idf"].info.run_id, keys)
    assert curve_of(client, again.info.run_id, keys) == first  # to the bit, after other runs in this process
    assert curve_of(client, other.info.run_id, keys) != first


@slow
def test_tf32_is_off_unless_asked(trained, compose_cfg, store):
    _, by_feat, seen = trained
    # PyTorch's own default lets cuDNN convolutions use TF32: the pinned runs started with it on, and ran without.
    assert all(s["modes"] == ("ieee", "ieee") for s in seen.values())
    try:
        assert train(smoke_cfg(compose_cfg, "video.enabled=false", "tf32=true")) == "finished"
        assert precision_modes() == ("tf32", "tf32")
    finally:
        import torch

        torch.backends.cudnn.conv.fp32_precision = torch.backends.cuda.matmul.fp32_precision = "ieee"
    _, [tf32] = runs(store)
    assert tf32.data.tags["run_key"] != by_feat["rf"].data.tags["run_key"]  # a TF32 run is another experiment


@slow
def test_bf16_on_a_cpu_without_bf16_kernels_warns(trained, compose_cfg, store, caplog):
    import torch

    # Where oneDNN has no bf16 kernels (AVX2 CPUs), bf16 convolutions take a slow path: say so, then train as asked.
    without = not torch.ops.mkldnn._is_mkldnn_bf16_supported()
    with caplog.at_level("WARNING", logger="curiosity.run.trainer"):
        assert train(smoke_cfg(compose_cfg, "video.enabled=false", "precision=bf16")) == "finished"
    assert ("precision=bf16 on a CPU without bf16 kernels" in caplog.text) == without
    _, _, seen = trained
    assert not [line for s in seen.values() for line in s["warnings"] if "precision=bf16" in line]  # fp32: no word


@slow
def test_kill_9_then_rerun_resumes_with_continuous_metric_steps(tmp_path, store):
    # 12 updates; env workers, which the killed trainer leaves behind
    args = [
        "scale=smoke",
        *PLUMBING,
        "scale.total_steps=1536",
        "checkpoint_minutes=0",
        "progress=false",
        "env_workers=2",
    ]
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
        time.sleep(0.5)  # each poll is a store query, on the core the trainer runs on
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
