"""Every name a run records comes from one place, curiosity/schema.py: no bare literal of a tag, metric,
episode extra or artifact name elsewhere in the package, the analysis or the benchmarks (a renamed
metric would otherwise silently empty the tables); learn() returns exactly the metrics the schema
lists; and every config param the analysis reads is a key of the config.

The tests themselves write and read the names as literals on purpose: they pin the schema from
outside, so renaming a name in schema.py fails them instead of passing silently."""

from __future__ import annotations

import ast
import dataclasses
import re

import numpy as np
import pytest
import torch

from curiosity import config, schema
from curiosity.envs import config_classes
from tests.conftest import ROOT
from tests.test_style import python_files

SCANNED = ("curiosity", "analysis", "benchmarks", "run.py")
EXTRAS = {schema.VISITED_ROOMS, schema.LEVELS, schema.SUCCESS, schema.ROOMS_PER_EPISODE, schema.TV_PRESSES,
          schema.BOUNCES, schema.BALLS_LOST, schema.DISTANCE, schema.DISPLACEMENT}  # fmt: skip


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


def test_learn_returns_exactly_the_metrics_the_schema_lists_and_must_be_finite_is_among_them():
    from curiosity.algo.ppo import learn
    from curiosity.algo.reward import RewardNormalizer
    from curiosity.config import AgentConfig
    from tests.test_pipeline import make_agent, real_rollout

    agent, cfg = make_agent("idf"), AgentConfig(update_epochs=1)
    metrics = learn(agent, torch.optim.Adam(agent.parameters()), RewardNormalizer(cfg.gamma), real_rollout(agent),
                    cfg, np.random.default_rng(0))  # fmt: skip
    assert sorted(metrics) == sorted(schema.LEARN_METRICS)
    assert set(schema.MUST_BE_FINITE) < set(schema.LEARN_METRICS)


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
