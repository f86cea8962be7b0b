"""Every config option composes; bad input fails before training with the bad value and the valid choices."""

import dataclasses
import itertools
import re
import sys

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from curiosity import schema
from curiosity.config import AgentConfig, Config, ConfigError, FeatConfig, flatten, to_plain
from curiosity.envs import config_classes
from curiosity.envs.atari import AtariConfig
from curiosity.schema import run_key
from curiosity.study.validation import validate
from tests.conftest import CONF, cli

ENVS = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
FEATS = sorted(p.stem for p in (CONF / "feat").glob("*.yaml"))
AGENTS = sorted(p.stem for p in (CONF / "agent").glob("*.yaml"))
SCALES = sorted(p.stem for p in (CONF / "scale").glob("*.yaml"))


def test_options_exist():
    assert FEATS == ["idf", "pixels", "rf", "vae"]
    assert {"curiosity", "extrinsic", "ext_int"} <= set(AGENTS)
    assert {"paper", "laptop", "smoke"} <= set(SCALES)


@pytest.mark.parametrize("env,feat", list(itertools.product(ENVS, FEATS)))
def test_every_env_and_feat_composes_and_validates(compose_cfg, env, feat):
    needs = {"gym": ["env.id=ALE/Pong-v5"]}.get(env, [])  # env=gym alone is refused (tests/test_maze.py)
    cfg = validate(compose_cfg([f"env={env}", f"feat={feat}", *needs]))
    assert isinstance(cfg, Config) and cfg.feat.kind == feat


@pytest.mark.parametrize("agent,scale", list(itertools.product(AGENTS, SCALES)))
def test_every_agent_and_scale_composes_and_validates(compose_cfg, agent, scale):
    cfg = validate(compose_cfg([f"agent={agent}", f"scale={scale}"]))
    assert cfg.agent.name == agent and cfg.scale.name == scale


def test_defaults_are_the_papers(compose_cfg):
    cfg = validate(compose_cfg())
    a, s = cfg.agent, cfg.scale
    assert (s.num_envs, s.num_steps, a.num_minibatches, a.update_epochs) == (128, 128, 8, 3)
    assert (a.lr, a.clip_coef, a.ent_coef, a.gamma, a.gae_lambda) == (1e-4, 0.1, 0.001, 0.99, 0.95)
    assert (a.ext_coeff, a.int_coeff, a.use_dones, a.norm_rew, a.norm_adv) == (0.0, 1.0, False, True, True)
    assert (cfg.env.game, cfg.env.noop_max, cfg.env.frame_skip, cfg.env.max_episode_steps) == ("Breakout", 30, 4, 4500)
    assert cfg.env.sticky_actions == 0.0 and cfg.feat.kind == "rf" and s.obs_norm_steps == 10000


def test_the_composed_defaults_are_the_schemas_which_the_run_key_rule_reads(compose_cfg):
    # One source for every default: the dataclasses. A YAML default that differed from its dataclass
    # default would re-key every run, since the run_key rule compares a key with the dataclass's.
    composed = flatten(to_plain(validate(compose_cfg())))
    defaults = flatten(to_plain(Config(env=AtariConfig(), feat=FeatConfig(kind="rf"))))
    assert composed.keys() == defaults.keys()
    assert {k: v for k, v in composed.items() if defaults[k] != v} == {}


IDENTITY_KEYS = ("kind", "name")  # what an option file names itself by


def option_values(group: str, option: str) -> dict:
    """The config values an option file (or config.yaml) sets, flattened under their section."""
    path = CONF / "config.yaml" if group == "config" else CONF / group / f"{option}.yaml"
    data = OmegaConf.to_container(OmegaConf.load(path))
    data = {k: v for k, v in (data or {}).items() if k not in ("defaults", "hydra")}
    return flatten(data) if group in ("scale", "config") else flatten({group: data})


@pytest.mark.parametrize("group", ["config", "env", "feat", "agent", "scale", "tracking"])
def test_no_option_file_repeats_a_schema_default(group):
    families = config_classes()
    repeated = []
    options = ["config"] if group == "config" else sorted(p.stem for p in (CONF / group).glob("*.yaml"))
    for option in options:
        values = option_values(group, option)
        if group == "env" and option not in families:
            continue  # an env set (atari48, ...): sweeper params, no config values
        base = Config(env=families[option]() if group == "env" else AtariConfig(), feat=FeatConfig(kind="rf"))
        defaults = flatten(to_plain(base))
        repeated += [f"{group}/{option}.yaml: {k}={v}" for k, v in values.items()
                     if k.rsplit(".", 1)[-1] not in IDENTITY_KEYS and defaults.get(k, object()) == v]  # fmt: skip
    assert not repeated, repeated


def test_the_repeat_check_sees_a_repeated_default(tmp_path, monkeypatch):
    (tmp_path / "feat").mkdir()
    (tmp_path / "feat" / "rf.yaml").write_text("kind: rf\ndim: 512\n")  # 512 is FeatConfig's default dim
    monkeypatch.setattr(sys.modules[__name__], "CONF", tmp_path)
    with pytest.raises(AssertionError, match="feat/rf.yaml: feat.dim=512"):
        test_no_option_file_repeats_a_schema_default("feat")


def test_scale_presets_override_the_main_config(compose_cfg):
    smoke = validate(compose_cfg(["scale=smoke"]))
    assert not smoke.video.enabled and smoke.checkpoint_minutes == 0.0
    assert validate(compose_cfg(["scale=smoke", "video.enabled=true"])).video.enabled  # the CLI still wins


def test_unknown_group_option_lists_choices(compose_cfg):
    with pytest.raises(ConfigCompositionException, match="Could not find 'feat/icm'") as err:
        compose_cfg(["feat=icm"])
    assert re.search(r"Available options in 'feat':(\s+\w+)*\s+idf\b", str(err.value)), str(err.value)


def test_unknown_env_option(compose_cfg):
    with pytest.raises(ConfigCompositionException, match="Could not find 'env/atarii'"):
        compose_cfg(["env=atarii"])


def test_wrong_type_is_rejected(compose_cfg):
    with pytest.raises(ConfigCompositionException) as err:
        compose_cfg(["seed=abc"])
    assert "abc" in str(err.value.__cause__)


def test_an_unknown_feature_space_lists_the_known_ones(compose_cfg):
    with pytest.raises(ConfigError, match="unknown feat.kind='icm'; valid: idf, pixels, rf, vae"):
        validate(compose_cfg(["feat.kind=icm"]))


def test_unknown_key_is_rejected(compose_cfg):
    with pytest.raises(ConfigCompositionException, match="sed"):
        compose_cfg(["sed=1"])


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
        (["feat=vae", "feat.layernorm=true"], "feat.layernorm=true works with feat=rf or feat=idf"),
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


def test_run_key_ignores_volatile_keys_only(compose_cfg):
    base = run_key(validate(compose_cfg(["scale=smoke"])))
    assert base == run_key(validate(compose_cfg(["scale=smoke", "device=cpu", "env_workers=0", "threads=1"])))
    assert base == run_key(validate(compose_cfg(["scale=smoke", "tracking.experiment=other", "checkpoint_minutes=3"])))
    assert base != run_key(validate(compose_cfg(["scale=smoke", "seed=1"])))
    assert base != run_key(validate(compose_cfg(["scale=smoke", "feat=idf"])))
    assert base != run_key(validate(compose_cfg(["scale=smoke", "env.game=Pong"])))


# Keys of runs made before the run-key rule froze its key set (v0.1). If one changes, every finished
# run of an existing study would be trained again: register a new key's default instead (schema.py).
# Those Atari runs stepped the Python path, which env.backend=python names now (schema.KEYED_UNLESS).
PINNED_RUN_KEYS = {
    ("scale=smoke", "env.backend=python"): "4cf1737292ec65f9",
    ("env=mario", "feat=idf"): "2457ef80ddd891c6",
    ("agent=random", "env.game=Seaquest", "scale=laptop", "env.backend=python"): "0ed085dc731792da",
    ("env=pong2p", "feat=vae", "precision=bf16"): "0ddd8621a2b7b5c3",
    # Each family's config lives in its module (curiosity/envs): moving it there keyed no run anew.
    ("env=juggling",): "89b84f07b75a4484",
    ("env=ant", "feat=idf"): "849cfb69c5bfe666",
    ("env=maze", "feat=vae"): "8639a06c2f3a22f2",
    ("env=gym", "env.id=CartPole-v1"): "b255eee69431bdec",
    ("env=juggling", "feat=pixels", "agent=ext_int"): "97e78f1ab5323043",
}


@pytest.mark.parametrize("overrides,key", PINNED_RUN_KEYS.items())
def test_run_keys_of_earlier_runs_never_change(compose_cfg, overrides, key):
    assert run_key(validate(compose_cfg(list(overrides)))) == key


def test_the_vector_env_keys_its_runs_anew_since_its_frames_differ(compose_cfg):
    # Its frames are not the Python path's (docs/authors-code.md), so a run on it neither resumes
    # nor skips a run of the other frames: auto and vector key apart from python, and from each other.
    python = run_key(validate(compose_cfg(["scale=smoke", "env.backend=python"])))
    keys = {run_key(validate(compose_cfg(["scale=smoke", *b]))) for b in ([], ["env.backend=vector"])}
    assert python == PINNED_RUN_KEYS[("scale=smoke", "env.backend=python")] and python not in keys and len(keys) == 2


def test_a_new_key_at_its_default_keeps_every_run_key(compose_cfg, monkeypatch):
    """An option added later (here: a new PPO knob) re-keys a run only when it is set to a non-default value."""

    @dataclasses.dataclass
    class NewerAgentConfig(AgentConfig):
        target_kl: float = 0.0  # an option a later version might add

    pinned = ("scale=smoke", "env.backend=python")
    cfg = validate(compose_cfg(list(pinned)))
    newer = dataclasses.replace(cfg, agent=NewerAgentConfig(**dataclasses.asdict(cfg.agent)))
    assert run_key(newer) == PINNED_RUN_KEYS[pinned]
    changed = dataclasses.replace(newer, agent=dataclasses.replace(newer.agent, target_kl=0.02))
    assert run_key(changed) != run_key(newer)
    # A key of the frozen set is hashed even at its default, as before the rule, for old runs: the
    # default seed is in the pinned key, and out of the frozen set the same config would key otherwise.
    assert cfg.seed == 0 and "seed" in schema.KEYED_SINCE_V1
    monkeypatch.setattr(schema, "KEYED_SINCE_V1", schema.KEYED_SINCE_V1 - {"seed"})
    assert run_key(cfg) != PINNED_RUN_KEYS[pinned]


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
    "env.max_episode_steps=0",  # mario, pong2p, gym: no cap beyond the game's own end
    "env.action_bins=0",  # gym: discrete actions as they are, no binning of a continuous space
    "env.camera_yaw=-1.0", "env.camera_pitch=-1.0",  # degrees
}  # fmt: skip
FAMILY_BASES = {"atari": [], "mario": ["env=mario"], "pong2p": ["env=pong2p"], "maze": ["env=maze"],
                "juggling": ["env=juggling"], "ant": ["env=ant"], "gym": ["env=gym", "env.id=CartPole-v1"]}  # fmt: skip


def numeric_keys(node, prefix=""):
    for key in node.keys():
        value = node[key]
        if hasattr(value, "keys"):
            yield from numeric_keys(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            yield f"{prefix}{key}", type(value)


@pytest.mark.parametrize("family", sorted(FAMILY_BASES))
def test_every_number_of_the_schema_refuses_what_cannot_work(compose_cfg, family):
    """A sweep of the schema: NaN, infinity, -1 and 0 in every numeric key (the family's env keys, and for
    atari every other key), each refused by name, unless it means something (MEANINGFUL)."""
    from omegaconf import OmegaConf

    base = compose_cfg(["scale=smoke", "video.enabled=true", *FAMILY_BASES[family]])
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
