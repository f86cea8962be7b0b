"""curiosity/study/configstore.py: the env sets and the paper's 54 environments, each at its family's settings."""

from __future__ import annotations

import pytest
import yaml

from curiosity.envs import env_fn
from curiosity.envs.atari import AtariConfig
from curiosity.study.configstore import paper_envs
from curiosity.study.validation import validate
from tests.conftest import CONF


def games_of(env_set: str) -> list[str]:
    params = yaml.safe_load((CONF / "env" / f"{env_set}.yaml").read_text())["hydra"]["sweeper"]["params"]
    return [g.strip() for g in params["env.game"].split(",")]


ATARI48 = games_of("atari48")


def test_env_sets():
    assert len(ATARI48) == len(set(ATARI48)) == 48
    assert "Hero" not in ATARI48 and "Pitfall" not in ATARI48
    assert games_of("atari8") == [
        "BeamRider", "Breakout", "MontezumaRevenge", "Pong", "Qbert", "Riverraid", "Seaquest", "SpaceInvaders"
    ]  # fmt: skip
    assert sorted(games_of("atari_sparse5")) == sorted(
        ["Gravitar", "Freeway", "Venture", "PrivateEye", "MontezumaRevenge"]
    )
    assert set(games_of("atari8")) <= set(ATARI48) and set(games_of("atari_sparse5")) <= set(ATARI48)


@pytest.mark.parametrize("game", ATARI48)
def test_every_atari48_game_resolves_and_builds(game):
    env = env_fn(AtariConfig(game=game))()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84)
    env.step(0)
    env.close()


def test_the_paper_envs_are_the_54_at_their_familys_settings(compose_cfg):
    envs = paper_envs()
    assert len(envs) == 54 and len([e for e, (kind, _) in envs.items() if kind == "atari"]) == 48
    assert {"Mario", "Pong2P", "Juggling", "Ant", "Maze", "MazeTV"} <= set(envs)
    jug = validate(compose_cfg(["+paper_env=Juggling", "scale=laptop"]))
    assert (jug.env.kind, jug.scale.num_envs, jug.agent.update_epochs) == ("juggling", 32, 6)
    assert jug.scale.total_steps == 122_880  # the budget stays the preset's
    tv = validate(compose_cfg(["+paper_env=MazeTV"]))
    assert tv.env.tv and (tv.scale.num_envs, tv.scale.num_steps) == (32, 512)
    assert tv.agent.update_epochs == 8 and tv.feat.batchnorm
    alien = validate(compose_cfg(["+paper_env=Alien"]))
    assert (alien.env.game, alien.scale.num_envs, alien.agent.update_epochs) == ("Alien", 128, 3)
    with pytest.raises(Exception, match=r"(?s)paper_env/Pitfall.*Available options"):
        compose_cfg(["+paper_env=Pitfall"])
