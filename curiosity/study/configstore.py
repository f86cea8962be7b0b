"""What Hydra composes from besides conf/: the schema of every key (curiosity/config.py), each env
family's (found in its module, curiosity/envs), and the paper's 54 environments as the `paper_env` group.

Every entry point that composes a config calls `register_configs()` once, after
`curiosity.process.configure()`: run.py (and so every sweep job, which imports it or calls its main),
and the tests. Later calls change nothing.
"""

from __future__ import annotations

import functools
from pathlib import Path

from hydra.core.config_store import ConfigStore

from curiosity.config import Config
from curiosity.envs import config_classes

# The paper's 54 environments (its Figure 1), each with the settings its appendix gives its family, as
# the options of the `paper_env` group: `+paper_env=Juggling` trains one, sweeps/paper54.yaml all 54.
# The budget stays the scale preset's (the appendix gives none per family). The Atari games are
# conf/env/atari48.yaml's list, the one place it lives.
PAPER_FAMILY_SETTINGS: dict[str, dict] = {
    "atari": {},  # 128 envs, 128-step rollouts, 3 epochs: the defaults
    "mario": {},
    "pong2p": {},
    "juggling": {"scale": {"num_envs": 32}, "agent": {"update_epochs": 6}},
    "ant": {"scale": {"num_envs": 32}, "agent": {"update_epochs": 6}},
    "maze": {"scale": {"num_envs": 32, "num_steps": 512}, "agent": {"update_epochs": 8}, "feat": {"batchnorm": True}},
}
PAPER_ENVS_BESIDE_ATARI = {"Mario": ("mario", {}), "Pong2P": ("pong2p", {}), "Juggling": ("juggling", {}),
                           "Ant": ("ant", {}), "Maze": ("maze", {}), "MazeTV": ("maze", {"tv": True})}  # fmt: skip

ATARI48 = Path(__file__).resolve().parents[2] / "conf" / "env" / "atari48.yaml"


@functools.cache
def register_configs() -> None:
    """The schema of every key and every env family, and the paper's environments, in Hydra's ConfigStore."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    for kind, cls in config_classes().items():
        cs.store(group="schema/env", name=kind, node=cls)
    if ATARI48.exists():  # beside conf/, as run.py is; a copy of the package without it has no paper_env group
        for name, (kind, env) in paper_envs().items():
            node = {"defaults": [{"override /env": kind}], "env": env, **PAPER_FAMILY_SETTINGS[kind]}
            cs.store(group="paper_env", name=name, node=node, package="_global_")


def atari48_games() -> list[str]:
    from omegaconf import OmegaConf

    return [g.strip() for g in OmegaConf.load(ATARI48).hydra.sweeper.params["env.game"].split(",")]


def paper_envs() -> dict[str, tuple[str, dict]]:
    """Each of the paper's 54 environments: its name -> (env family, env values)."""
    return {**{game: ("atari", {"game": game}) for game in atari48_games()}, **PAPER_ENVS_BESIDE_ATARI}
