"""curiosity/run/finetune.py: a run starts from another's weights (Mario level transfer), or says why it cannot."""

from __future__ import annotations

import pytest
import torch
from mlflow import MlflowClient

from curiosity.config import ConfigError
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import unnamed_metrics


def smoke(compose_cfg, *extra):
    return validate(
        compose_cfg(["env=mario", "scale=smoke", "env_workers=0", "threads=1", "env.max_episode_steps=20", *extra])
    )


@pytest.mark.slow
def test_fine_tuning_starts_from_the_pretrained_weights_and_keeps_training(compose_cfg, store, tmp_path):
    assert train(smoke(compose_cfg, "env.level=1-1")) == "finished"
    assert train(smoke(compose_cfg, "env.level=1-2", "init_from=env.level:1-1")) == "finished"
    client = MlflowClient(store)
    exp = client.get_experiment_by_name("curiosity").experiment_id
    [pre] = client.search_runs([exp], "tags.env = 'Mario-1-1'")
    [fine] = client.search_runs([exp], "tags.env = 'Mario-1-2'")
    assert fine.data.tags["init_from_run"] == pre.info.run_id
    assert not unnamed_metrics(pre) and not unnamed_metrics(fine)

    def agent_state(run):
        path = client.download_artifacts(run.info.run_id, run.data.tags["checkpoint"], str(tmp_path))
        return torch.load(path, weights_only=True)["agent"]

    a, b = agent_state(pre), agent_state(fine)
    # The observation statistics came with the weights (1-2 computes none of its own) ...
    assert torch.equal(a["obs_norm.mean"], b["obs_norm.mean"])
    # ... and the frozen random features are the pre-trained ones, while the policy trained on.
    rf = [k for k in a if k.startswith("features.")]
    assert rf and all(torch.equal(a[k], b[k]) for k in rf)
    assert not torch.equal(a["policy.logits.weight"], b["policy.logits.weight"])

    # The same start by run id, and by checkpoint file.
    path = client.download_artifacts(pre.info.run_id, pre.data.tags["checkpoint"], str(tmp_path / "ckpt"))
    for source in (pre.info.run_id, path):
        assert train(smoke(compose_cfg, "env.level=1-3", f"init_from={source}")) == "finished"


@pytest.mark.slow
def test_init_from_errors(compose_cfg, store):
    with pytest.raises(ConfigError, match="is not in this experiment; train it first"):
        train(smoke(compose_cfg, "env.level=1-2", "init_from=env.level:1-1"))
    atari = validate(compose_cfg(["scale=smoke", "env_workers=0", "env.max_episode_steps=20"]))
    assert train(atari) == "finished"
    run_id = (
        MlflowClient(store)
        .search_runs([MlflowClient(store).get_experiment_by_name("curiosity").experiment_id])[0]
        .info.run_id
    )
    with pytest.raises(ConfigError, match="its networks do not fit this run's"):
        train(smoke(compose_cfg, f"init_from={run_id}"))  # Breakout's 4 actions, Mario's 14
    with pytest.raises(ConfigError, match="valid: a run id"):
        validate(compose_cfg(["init_from=yesterday"]))
    with pytest.raises(ConfigError, match="env.lvl is not a key of env=mario"):
        validate(compose_cfg(["env=mario", "init_from=env.lvl:1-1"]))
