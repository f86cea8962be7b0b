"""curiosity/study/validation.py: input that cannot train fails before anything starts, naming the bad value
and the valid choices."""

from __future__ import annotations

import pytest
from mlflow import MlflowClient

from curiosity.config import ConfigError
from curiosity.envs import families
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli


def test_an_unknown_feature_space_lists_the_known_ones(compose_cfg):
    with pytest.raises(ConfigError, match="unknown feat.kind='icm'; valid: idf, pixels, rf, vae"):
        validate(compose_cfg(["feat.kind=icm"]))


@pytest.mark.parametrize(
    "override,key,valid",
    [("+sed=1", "sed", "seed"), ("+feat.dimm=1", "feat.dimm", "dim"), ("+env.gmae=Pong", "env.gmae", "game")],
)
def test_plus_keys_that_slip_past_the_schema_are_caught(compose_cfg, override, key, valid):
    cfg = compose_cfg([override])  # Hydra lets these through
    with pytest.raises(ConfigError, match=f"unknown config key '{key}'") as err:
        validate(cfg)
    assert valid in str(err.value)


def test_num_envs_must_divide_into_minibatches(compose_cfg):
    with pytest.raises(ConfigError, match="scale.num_envs=100 is not divisible by agent.num_minibatches=8") as err:
        validate(compose_cfg(["scale.num_envs=100"]))
    assert "[1, 2, 4, 5, 10, 20, 25, 50, 100]" in str(err.value)


@pytest.mark.parametrize(
    "overrides,match",
    [
        (["env.game=Breakot"], "unknown Atari game env.game='Breakot'. Did you mean Breakout"),
        (["scale.total_steps=10"], "less than one update"),
        (["feat=vae", "feat.layernorm=true"], "feat.layernorm=true works with feat=idf or feat=rf, not feat=vae"),
        (["device=tpu"], "device='tpu'; valid: auto, cpu, cuda"),
        (["scale.num_envs=0"], "scale.num_envs=0 must be a positive integer"),
        (["env.sticky_actions=1.5"], r"env.sticky_actions=1.5 must be in \[0, 1\)"),
        (["env_workers=1000"], r"env_workers=1000; valid: -1 \(one per core\), 0 \(in-process\) or a count up to "),
        (["video.max_steps=-5"], r"video.max_steps=-5 must be >= 1 \(or video.enabled=false\)"),
    ],
)
def test_inconsistent_values(compose_cfg, overrides, match):
    with pytest.raises(ConfigError, match=match):
        validate(compose_cfg(overrides))


def test_cli_reports_config_errors_cleanly(tmp_path, empty_store):
    out = cli(["scale=smoke", "env.game=Breakot"], cwd=tmp_path, timeout=120)
    assert out.returncode == 2
    assert "unknown Atari game env.game='Breakot'" in out.stderr + out.stdout
    assert "Traceback" not in out.stderr + out.stdout
    assert not (tmp_path / "mlflow.db").exists()  # nothing was created or trained
    out = cli(["scale=smoke", "feat=icm"], cwd=tmp_path, timeout=120)
    assert out.returncode != 0 and "Could not find 'feat/icm'" in out.stderr


# Numbers that look hostile but mean something (the schema's comments in curiosity/config.py say what).
MEANINGFUL = {
    "seed=0", "threads=0", "env_workers=-1", "env_workers=0",  # 0 threads: every core; -1 workers: one per core
    "agent.ext_coeff=-1.0", "agent.int_coeff=-1.0",  # a reward to avoid (novelty aversion) is an experiment
    "env.noop_max=0",  # no random no-ops at reset
    "env.max_episode_steps=0",  # a family whose episodes end on their own: no cap beyond that end
    "env.action_bins=0",  # gym: discrete actions as they are, no binning of a continuous space
    "env.camera_yaw=-1.0", "env.camera_pitch=-1.0",  # degrees
}  # fmt: skip


NEEDS = {"gym": ["env.id=CartPole-v1"]}  # a family that composes only with more than its defaults


def numeric_keys(node, prefix=""):
    for key in node.keys():
        value = node[key]
        if hasattr(value, "keys"):
            yield from numeric_keys(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            yield f"{prefix}{key}", type(value)


@pytest.mark.parametrize("family", sorted(families()))  # a new family is swept too
def test_every_number_of_the_schema_refuses_what_cannot_work(compose_cfg, family):
    """A sweep of the schema: NaN, infinity, -1 and 0 in every numeric key (the family's env keys, and for
    atari every other key), each refused by name, unless it means something (MEANINGFUL)."""
    from omegaconf import OmegaConf

    base = compose_cfg(["scale=smoke", "video.enabled=true", f"env={family}", *NEEDS.get(family, [])])
    validate(base)  # the family's defaults themselves are good
    accepted = []
    for key, kind in numeric_keys(base):
        if family != "atari" and not key.startswith("env."):
            continue
        for bad in (float("nan"), float("inf"), -1.0) if kind is float else (-1, 0):
            cfg = base.copy()
            OmegaConf.update(cfg, key, bad)
            try:
                validate(cfg)
            except ConfigError as err:
                assert key in str(err), (key, bad, str(err))
                continue
            if f"{key}={bad}" not in MEANINGFUL:
                accepted.append(f"{key}={bad}")
    assert not accepted, f"accepted without a word (refuse them in curiosity/study/validation.py): {accepted}"


@pytest.mark.slow
@pytest.mark.parametrize(
    "override,match",
    [
        ("agent.int_coeff=nan", r"agent.int_coeff=nan must be a finite number"),
        ("agent.lr=0", r"agent.lr=0.0 must be in \(0, inf\]"),
        ("feat.dim=0", r"feat.dim=0 must be a positive integer"),
        ("scale.obs_norm_steps=0", r"scale.obs_norm_steps=0 must be >= 1"),
        ("seed=-1", r"seed=-1 must be >= 0"),
        ("threads=-1", r"threads=-1; valid: 0"),
        ("env_workers=-2", r"env_workers=-2; valid: -1"),
        ("device=cuda:99", r"device=cuda:99 but this machine has \d+ CUDA device\(s\); valid: auto, cpu"),
        ("device=tpu", r"device='tpu'; valid: auto, cpu, cuda"),
        ("tracking.uri=ftp://host/store", r"tracking.uri has an unknown scheme 'ftp'; valid: sqlite://, http://"),
        ("init_from=/nowhere/ckpt.pt", r"init_from='/nowhere/ckpt.pt': no such checkpoint file"),
        ("distributed.procs=0", r"distributed.procs=0; valid: 1 \(one process\) or more"),
        (
            "distributed.procs=3",
            r"scale.num_envs=8 does not divide among 3 ranks into agent.num_minibatches=4 "
            r"minibatches each; valid rank counts: \[1, 2\]",
        ),  # fmt: skip
        (
            "scale.num_envs=4000000 scale.total_steps=64000000",
            r"scale.num_envs=4000000 x scale.num_steps=16 needs at least \d+\.\d GiB",
        ),
    ],
)
def test_input_that_cannot_train_fails_in_validation(compose_cfg, override, match):
    with pytest.raises(ConfigError, match=match):
        validate(compose_cfg(["scale=smoke", *override.split()]))


@pytest.mark.slow
def test_bad_input_leaves_nothing_in_the_store(tmp_path, store, compose_cfg):
    out = cli(["scale=smoke", "agent.int_coeff=nan"], cwd=tmp_path)
    assert out.returncode == 2 and "agent.int_coeff=nan must be a finite number" in out.stdout + out.stderr
    assert "Traceback" not in out.stdout + out.stderr
    # A run id that is not in the store: refused before the run would be created.
    with pytest.raises(ConfigError, match="no such run in the store"):
        train(validate(compose_cfg(["scale=smoke", "env_workers=0", "init_from=" + "ab" * 16])))
    sweep = cli(["-m", "scale=smoke", "seed=0,1", "hydra.launcher.n_jobs=0"], cwd=tmp_path)
    assert sweep.returncode != 0 and "hydra.launcher.n_jobs=0; valid: a positive count" in sweep.stdout + sweep.stderr
    client = MlflowClient(store)
    exp = client.get_experiment_by_name("curiosity")
    assert exp is None or client.search_runs([exp.experiment_id]) == []


COMPOSE_LAST_LINE = "bad input: the command line does not compose (above); nothing was started"


@pytest.mark.slow
def test_a_command_line_that_does_not_compose_exits_2_and_creates_nothing(tmp_path, empty_store, compose_cfg):
    cases = {
        ("feat=nope",): "Could not find 'feat/nope'",  # an unknown option: Hydra lists the valid ones
        ("feat.dim=abc",): "could not be converted to Integer",
        ("-cd", str(ROOT / "sweeps"), "-cn", "nope"): "Cannot find primary config 'nope'",
        ("-m", "scale=smoke", "feat=rf,nope"): "Could not find 'feat/nope'",  # one bad value of a sweep
    }
    for args, says in cases.items():
        out = cli(list(args), cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr[-2000:])
        assert says in out.stderr and out.stderr.strip().splitlines()[-1] == COMPOSE_LAST_LINE, out.stderr[-2000:]
        assert "Traceback" not in out.stdout + out.stderr
    # A run to start from, named in a store that does not exist yet: refused without creating it.
    with pytest.raises(ConfigError, match="no such run: the store .* does not exist yet"):
        train(validate(compose_cfg(["scale=smoke", "env_workers=0", "init_from=" + "ab" * 16])))
    assert not (tmp_path / "mlflow.db").exists()


def test_ranks_asked_for_twice_are_refused(compose_cfg, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")  # a process torchrun started
    with pytest.raises(ConfigError, match=r"distributed.procs=2 in a process that is already one of 2 ranks"):
        validate(compose_cfg(["scale=smoke", "distributed.procs=2"]))
    with pytest.raises(ConfigError, match=r"does not divide among 2 ranks"):
        validate(compose_cfg(["scale=smoke", "agent.num_minibatches=8"]))
    assert validate(compose_cfg(["scale=smoke"])).distributed.procs == 1  # torchrun's 2 ranks of 4 envs each
