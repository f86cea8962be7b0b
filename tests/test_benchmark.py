"""The throughput harness never rots (--quick), and bf16 stays numerically close to fp32."""

import importlib.util
import re
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.conftest import ROOT

SCRIPT = ROOT / "benchmarks" / "throughput.py"


def load_script(name: str, monkeypatch):
    """A script of benchmarks/ as a module, with its folder on sys.path as when it runs (its siblings import)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_quick_benchmark_prints_a_table():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--storage", "--env", "atari"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Breakout, 8 envs" in out.stdout
    row = next(line for line in out.stdout.splitlines() if line.startswith("| rf | fp32 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "vector"  # env.backend=auto on Breakout
    e2e, ceiling, ratio = float(cells[3]), float(cells[4]), float(cells[5])
    assert e2e > 0 and ceiling > 0 and ratio == pytest.approx(e2e / ceiling, rel=0.05, abs=0.02)  # SPS are rounded
    assert re.search(r"Storage at 2048 envs x 128 steps: .* \(ratio 1\.0\d\d;", out.stdout)


@pytest.mark.parametrize("env", ["atari", "mario", "pong2p", "maze", "juggling", "ant"])
def test_every_benchmark_env_has_its_config_and_a_label_the_estimate_prices_it_by(env, monkeypatch):
    # Beyond --env atari (above), the harness differs per env only here: the env's config, and the label
    # its rows are recorded under, which dry runs map back to the family (curiosity.study.estimate).
    from curiosity.study.estimate import family_of

    throughput = load_script("throughput", monkeypatch)
    args = SimpleNamespace(env=env, game="Breakout", level="1-1")
    assert throughput.env_config(args).kind == env
    assert family_of(throughput.env_label(args)) == env


@pytest.mark.parametrize("feat", ["rf", "idf", "vae", "pixels"])
def test_bf16_intrinsic_rewards_and_losses_match_fp32(feat, monkeypatch):
    # The tolerance stated in docs/performance.md: every quantity within 2% (mean relative difference) and
    # intrinsic rewards correlated above 0.999 with their fp32 values. A quarter of `--numerics`'s
    # batch (8 envs x 32 steps): on a CPU without bf16 kernels bf16 is 18x slower (docs/performance.md).
    from curiosity.envs.atari import AtariConfig

    result = load_script("numerics", monkeypatch).numerics(AtariConfig(game="Breakout"), [feat], 2, 8, 32)[feat]
    assert result["reward_corr"] > 0.999
    for key, rel in result["rel_diff"].items():
        assert rel < 0.02, (key, rel)


def test_unknown_env_is_refused_with_the_choices():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--no-append", "--env", "doom"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode != 0 and "--env 'doom': choose one of atari, mario, pong2p, maze" in out.stderr


GPU_CHECK = ROOT / "benchmarks" / "gpu_check.py"


@pytest.mark.slow
def test_gpu_check_quick_runs_on_cpu_and_writes_one_results_file(tmp_path):
    # What `bash benchmarks/gpu_check.sh --quick` runs once install.sh (done: this suite runs in its venv) is through.
    assert 'python benchmarks/gpu_check.py --out "$out" "$@"' in (ROOT / "benchmarks" / "gpu_check.sh").read_text()
    out_file = tmp_path / "gpu.md"
    out = subprocess.run([sys.executable, str(GPU_CHECK), "--out", str(out_file), "--quick"],
                         capture_output=True, text=True, timeout=280)  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out_file.read_text()
    assert "(--quick: CPU, tiny settings)" in text and "**PASS**" in text
    lockstep = [line for line in text.splitlines() if re.match(r"\| (rf|idf) \| (fp32|bf16) \| \d \|", line)]
    assert len(lockstep) == 4  # rf x fp32, bf16 x 2 updates (the full check adds idf)
    rows = [line for line in text.splitlines() if re.match(r"\| [12] \| rf \| fp32 \|", line)]
    assert [row.split("|")[1].strip() for row in rows] == ["1", "2"]  # env_lumps 1 and 2
    assert "of env-only" in text


def test_gpu_check_lockstep_catches_a_learner_that_differs(monkeypatch):
    # The comparison can fail: the second learner's weights start 5 % off (as a broken device kernel
    # would leave them after an update), and the check must see it.
    module = load_script("gpu_check", monkeypatch)
    import copy

    import torch

    def perturbed(agent):
        twin = copy.deepcopy(agent)
        with torch.no_grad():
            for p in twin.parameters():
                p.mul_(1.05)
        return twin

    args = SimpleNamespace(env="atari", game="Breakout", level="1-1", device="cpu", threads=2, workers=0, tf32=False,
                           num_envs=4, num_steps=16, epochs=1, minibatches=2, updates=1)  # fmt: skip
    assert module.lockstep(args, "rf", "fp32")["worst"] == 0.0
    monkeypatch.setattr(module, "deepcopy", perturbed)
    assert module.lockstep(args, "rf", "fp32")["worst"] > module.TOLERANCE


@pytest.mark.slow
def test_the_interleaved_step_benchmark_prints_every_variant():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ab_update.py"), "--feats", "rf", "--precision",
                          "bf16", "--num-envs", "8", "--num-steps", "16", "--repeats", "1"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line for line in out.stdout.splitlines() if line.startswith("| rf | bf16 |")]
    assert [row.split("|")[3].strip() for row in rows] == ["before", "+ fused Adam", "+ bf16 obs"]
    assert rows[0].endswith("| 1.00x |")


def forward_flops(net, x) -> list[float]:
    """Each conv and dense layer's forward FLOPs per sample (2 x multiply-adds), in call order."""
    import torch

    out = []

    def hook(module, _, y):
        out.append(2 * y[0].numel() * module.weight[0].numel())  # every output value: one row of the weight

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)]
    with torch.no_grad():
        net(*x)
    for handle in handles:
        handle.remove()
    return out


@pytest.mark.slow
def test_the_roofline_counts_each_parts_flops_as_the_layers_imply():
    # Random features, T = 16 steps, 1 epoch: the rollout's policy passes (T + 1 per env: the last
    # values too), the reward pass (features of T + 1 frames, the dynamics model on T), and the epoch:
    # forward and backward of the policy and the dynamics model (3x their forward, less the input
    # gradient of each one's first layer: the frames, and features the dynamics loss never trains).
    # Were the random features recomputed in the epoch, optimisation would count their forward too.
    import torch

    from curiosity.algo.actions import ActionHeads
    from curiosity.algo.dynamics import MLPDynamics
    from curiosity.algo.networks import Policy, SmallConvNet

    spec = importlib.util.spec_from_file_location("roofline", ROOT / "benchmarks" / "roofline.py")
    roofline = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(roofline)
    steps = 16
    parts = roofline.flops_per_step("rf", "fp32", steps, epochs=1)
    frames, heads = torch.zeros(1, 4, 84, 84), ActionHeads(4)  # Breakout: 4 actions
    policy = forward_flops(Policy((4, 84, 84), 4), [frames])
    features = forward_flops(SmallConvNet((4, 84, 84), 512), [frames])
    dynamics = forward_flops(MLPDynamics(512, heads), [torch.zeros(1, 512), torch.zeros(1, dtype=torch.long)])
    assert len(policy) == 8 and len(dynamics) == 10  # 3 convs, fc, 2 hidden, 2 heads; 1 + 4 x 2 + 1 dense
    assert parts["policy"] == pytest.approx(sum(policy) * (steps + 1) / steps)
    assert parts["reward"] == pytest.approx(sum(features) * (steps + 1) / steps + sum(dynamics))
    expected = 3 * sum(policy) - policy[0] + 3 * sum(dynamics) - dynamics[0]
    assert parts["optimisation"] == pytest.approx(expected)


@pytest.mark.slow
def test_quick_roofline_prints_a_bound():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "roofline.py"), "--quick"],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    row = next(line for line in out.stdout.splitlines() if line.startswith("| rf | fp32 |"))
    bound = float(row.strip("| \n").split("|")[-1])
    assert 0 < bound < 1  # a share of env-only stepping
