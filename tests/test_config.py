"""curiosity/config.py: every option composes, and each option file only says what differs from the schema."""

from __future__ import annotations

import itertools
import re
import sys

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from curiosity.config import Config, FeatConfig, flatten, to_plain
from curiosity.envs import config_classes
from curiosity.envs.atari import AtariConfig
from curiosity.study.validation import validate
from tests.conftest import CONF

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
    needs = {"gym": ["env.id=ALE/Pong-v5"]}.get(env, [])  # env=gym alone is refused (tests/envs/test_gym_env.py)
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


def test_unknown_key_is_rejected(compose_cfg):
    with pytest.raises(ConfigCompositionException, match="sed"):
        compose_cfg(["sed=1"])
