"""curiosity/schema.py: every name a run records comes from one place, and run keys never change.

No bare literal of a tag, metric, episode extra or artifact name outside the schema, in the package,
the analysis or the benchmarks (a renamed metric would otherwise silently empty the tables); every
config param the analysis reads is a key of the config; the run keys of earlier runs are pinned.
The tests write and read the names as literals on purpose: they pin the schema from outside, so
renaming a name in schema.py fails them instead of passing silently."""

from __future__ import annotations

import ast
import dataclasses
import re

import pytest

from curiosity import config, schema
from curiosity.config import AgentConfig
from curiosity.envs import config_classes
from curiosity.schema import run_key
from curiosity.study.validation import validate
from tests.conftest import ROOT
from tests.test_style import python_files

SCANNED = ("curiosity", "analysis", "benchmarks", "run.py")


EXTRAS = {schema.VISITED_ROOMS, schema.LEVELS, schema.SUCCESS, schema.ROOMS_PER_EPISODE, schema.TV_PRESSES,
          schema.BOUNCES, schema.BALLS_LOST, schema.DISTANCE, schema.DISPLACEMENT}  # fmt: skip


def test_the_name_check_knows_every_episode_extra_the_trainer_logs():
    assert set(schema.EPISODE_EXTRAS) == EXTRAS


def constants() -> dict[str, str]:
    """value -> name of each string constant of the schema."""
    return {v: k for k, v in vars(schema).items() if k.isupper() and isinstance(v, str)}


def metric_and_artifact_names() -> set[str]:
    """Names distinctive enough that any exact literal of one is a use of it."""
    names = {v for v in constants() if re.match(r"^(int|ext|loss|ppo|perf|feat|env)/", v)}
    names |= {schema.env_metric(extra) for extra in EXTRAS}
    return names | {schema.CURVE_ARTIFACT, schema.VIDEO_ARTIFACT, schema.CHECKPOINT_NAME, schema.PARENT_RUN_ENV}


def tag_names() -> set[str]:
    return {value for value, name in constants().items() if name.endswith("_TAG")}


def docstrings(tree: ast.AST) -> set[int]:
    nodes = (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    return {id(n.body[0].value) for n in ast.walk(tree) if isinstance(n, nodes) and n.body and
            isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}  # fmt: skip


def is_tags(node: ast.AST) -> bool:
    """An expression that holds a run's tags: `tags`, `run.data.tags`, `new_tags`, ..."""
    return (isinstance(node, ast.Name) and node.id.endswith("tags")) or (
        isinstance(node, ast.Attribute) and node.attr.endswith("tags")
    )


def bare_names(source: str) -> list[str]:
    """Each literal use of a schema name in this source, as 'line: literal'."""
    tree = ast.parse(source)
    skip, exact, tags = docstrings(tree), metric_and_artifact_names(), tag_names()
    found = []

    def literal(node, names) -> None:
        if isinstance(node, ast.Constant) and node.value in names:
            found.append(f"{node.lineno}: {node.value!r}")

    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            literal(node, exact)
            for name in re.findall(r"\btags\.([\w.]+)\s*(?:=|!=|LIKE)", node.value):  # search filters
                if name in tags:
                    found.append(f"{node.lineno}: tags.{name} in a filter")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get":
            if is_tags(node.func.value) and node.args:
                literal(node.args[0], tags)
        elif isinstance(node, ast.Subscript) and is_tags(node.value):
            literal(node.slice, tags)
        elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict):
            target = ast.unparse(node.targets[0])
            names = tags if target.endswith("tags") else EXTRAS if "extra" in target else set()
            for key in node.value.keys:
                literal(key, names)
        elif isinstance(node, ast.keyword) and node.arg == "tags" and isinstance(node.value, ast.Dict):
            for key in node.value.keys:
                literal(key, tags)
    return found


def test_no_schema_name_is_spelled_out_outside_the_schema():
    schema_file = ROOT / "curiosity" / "schema.py"
    found = [f"{path.relative_to(ROOT)}:{hit}" for path in python_files(*SCANNED) if path != schema_file
             for hit in bare_names(path.read_text())]  # fmt: skip
    assert not found, found


@pytest.mark.parametrize(
    "source",
    [
        'metrics["ext/return_mean"] = 1.0',  # a metric
        'row.get("int/reward_mean")',
        'tags = {"env": label, "seed": "0"}',  # the trainer's identity tags
        'agent = run.data.tags.get("agent", "curiosity")',  # the analysis reading one
        "client.search_runs(ids, \"tags.is_sweep = 'true'\")",  # a search filter
        'info["episode_extra"] = {"visited_rooms": rooms}',  # an env's episode extra
        'client.create_run(exp, tags={"run_key": key})',
        'path = "curves/curve.csv"',
    ],
)
def test_the_name_check_sees_a_bare_name(source):
    assert bare_names(source), source


def test_the_name_check_leaves_other_strings_alone():
    source = '"""Logs ext/return_mean."""\nrow = {"env": 1}\nparser.add_argument("--env")\nx = cfg["feat"]\n'
    assert bare_names(source) == []


def config_keys() -> set[str]:
    """Every flattened key a run's params can have: the config's, with each env family's fields."""
    keys = set(config.flatten(config.to_plain(config.Config())))
    for family in config_classes().values():
        keys |= {f"env.{f.name}" for f in dataclasses.fields(family)}
    return keys


def test_every_param_the_analysis_reads_is_a_config_key():
    read = set()
    for path in python_files("analysis"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                key = node.value.removeprefix("config.")
                if re.fullmatch(r"(agent|env|feat|scale|tracking|video)\.[a-z_]+", key):
                    read.add(key)
    assert {"scale.total_steps", "env.frame_skip", "feat.kind", "agent.name"} <= read  # the check sees them
    assert not read - config_keys(), sorted(read - config_keys())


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
# scale=smoke cut an update into 8 minibatches when its key was pinned (4 since it runs on 2 ranks).
SMOKE = ("scale=smoke", "env.backend=python", "agent.num_minibatches=8")
PINNED_RUN_KEYS = {
    SMOKE: "4cf1737292ec65f9",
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
    python = run_key(validate(compose_cfg(list(SMOKE))))
    keys = {run_key(validate(compose_cfg([*SMOKE[::2], *b]))) for b in ([], ["env.backend=vector"])}
    assert python == PINNED_RUN_KEYS[SMOKE] and python not in keys and len(keys) == 2


def test_a_new_key_at_its_default_keeps_every_run_key(compose_cfg, monkeypatch):
    """An option added later (here: a new PPO knob) re-keys a run only when it is set to a non-default value."""

    @dataclasses.dataclass
    class NewerAgentConfig(AgentConfig):
        target_kl: float = 0.0  # an option a later version might add

    pinned = SMOKE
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
