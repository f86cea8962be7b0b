"""Typed schema of the Hydra config: what every key is, its type and its default.

Hydra merges every YAML option in `conf/` into these dataclasses, so a wrong type or an unknown key
in a file or on the command line fails while composing. The checks that need more than a type (and
that know the environment families) are curiosity/study/validation.py's `validate`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

# init_from: a run id, or env.<key>:<value> (the same config with that env value).
INIT_FROM = re.compile(r"^(?:[0-9a-f]{32}|env\.(?P<key>[a-z_]+):(?P<value>.+))$")


class ConfigError(ValueError):
    """A config value that cannot train: the message names the value and the valid choices."""


class Feat(Enum):
    rf = "rf"  # random features: a frozen, randomly initialised CNN
    idf = "idf"  # inverse-dynamics features
    vae = "vae"  # VAE posterior mean
    pixels = "pixels"  # normalised pixels, action-conditioned U-Net dynamics


class PolicyKind(Enum):
    ppo = "ppo"  # PPO on the mixed reward
    random = "random"  # uniform random actions: the baseline of the win-rate tables; nothing is trained


class Precision(Enum):
    fp32 = "fp32"
    bf16 = "bf16"  # bfloat16 autocast for the network passes; losses and rewards stay float32


@dataclass
class EnvConfig:
    """Base of every environment family; `kind` picks the factory in `curiosity.envs.FAMILIES`."""

    kind: str = MISSING


@dataclass
class AtariConfig(EnvConfig):
    """`*NoFrameskip-v4` semantics as in the authors' code (docs/authors-code.md §5.1)."""

    kind: str = "atari"
    game: str = "Breakout"
    noop_max: int = 30
    frame_skip: int = 4
    max_episode_steps: int = 4500
    sticky_actions: float = 0.0  # repeat_action_probability; the reference uses none
    # What steps the envs: vector (ale-py's C++ pool, curiosity/envs/atari_vector.py), python (the
    # reference's wrappers in worker processes) or auto: vector, except for a game whose run reads the
    # RAM (Montezuma's rooms), which the pool does not expose.
    backend: str = "auto"


@dataclass
class MarioConfig(EnvConfig):
    """Super Mario Bros on nes-py, with the reference's semantics (docs/authors-code.md §5.2)."""

    kind: str = "mario"
    level: str = "1-1"  # <world>-<stage>: where each episode starts; play continues to the next levels
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (episodes end at game over)


@dataclass
class Pong2PConfig(EnvConfig):
    """Two-player Pong: one agent plays both paddles through the joint action (docs/authors-code.md §5.3)."""

    kind: str = "pong2p"
    frame_skip: int = 4
    max_episode_steps: int = 0  # 0: none, as the reference (an episode is a whole game)


@dataclass
class MazeConfig(EnvConfig):
    """The paper's 9-room 3-D maze with a terminal reward, on MiniWorld (curiosity/envs/maze.py)."""

    kind: str = "maze"
    tv: bool = False  # the noisy TV: a fifth action shows a random picture on a wall of the start room
    room_size: float = 6.0  # metres per side of each of the 3x3 rooms (a forward step is 0.15 m)
    doorway: float = 1.5  # metres: the width of the openings between neighbouring rooms
    max_episode_steps: int = 3000  # the "big" Unity maze's limit in the nearest public glue code
    frame_skip: int = 1  # no action repeat, as that glue code


@dataclass
class JugglingConfig(EnvConfig):
    """The paper's Roboschool Juggling (one paddle, two balls) on PyBullet (curiosity/envs/juggling_world.py)."""

    kind: str = "juggling"
    action_bins: int = 5  # values per dimension of the paddle's 2-D velocity command: 5 x 5 = 25 actions (paper)
    tilt_degrees: float = 3.0  # the table's slope towards the paddle, which brings the balls back
    substeps: int = 8  # physics steps of 1/240 s per agent step, as Roboschool Pong (30 agent steps/s)
    max_lost: int = 3  # the episode ends when this many balls have passed the paddle (each is re-served)
    max_episode_steps: int = 10_000  # Roboschool Pong's time limit


@dataclass
class AntConfig(EnvConfig):
    """The paper's Roboschool Ant: PyBullet's AntBulletEnv-v0 from pixels (curiosity/envs/ant.py)."""

    kind: str = "ant"
    action_bins: int = 5  # torque values per joint, one categorical head per joint (8 heads)
    camera_distance: float = 3.0  # metres from the torso; the camera follows the ant
    camera_yaw: float = 0.0  # degrees, as pybullet-envs' own follow camera
    camera_pitch: float = -30.0
    max_episode_steps: int = 1000  # the env's own limit (it also ends an episode when the ant falls)


@dataclass
class GymConfig(EnvConfig):
    """Any registered Gymnasium env with image observations (or rgb_array rendering), through the same
    preprocessing as the paper's families: 84x84 grayscale, stack of 4 (curiosity/envs/gym_env.py)."""

    kind: str = "gym"
    id: str = ""  # e.g. MiniWorld-FourRooms-v0, ALE/Pong-v5, curiosity/Maze-v0; module:id imports module first
    frame_skip: int = 1  # repeat each action this many env steps, keep the last frame
    max_episode_steps: int = 0  # 0: the env's own time limit
    action_bins: int = 0  # continuous (Box) actions: this many values per dimension, all combinations; 0: none
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make


@dataclass
class FeatConfig:
    kind: Feat = MISSING
    dim: int = 512
    layernorm: bool = False  # parameter-free layer norm of the features (reference --layernorm; rf/idf only)
    batchnorm: bool = False  # non-affine batch norm on the embedding (paper: Unity and Mario generalisation)
    spherical: bool = True  # vae only: one learned scalar pixel scale (reference 'vaesph')


@dataclass
class AgentConfig:
    """What PPO optimises: PPO as the authors' code runs it, run.py's argparse defaults and the clip
    range cppo_agent.py hard-codes (docs/authors-code.md §7). The agent group (conf/agent/) sets only
    the reward mix and whether dones cut the return; the defaults are agent=curiosity."""

    name: str = "curiosity"
    policy: PolicyKind = PolicyKind.ppo
    ext_coeff: float = 0.0  # the game reward is never seen
    int_coeff: float = 1.0
    use_dones: bool = False  # False: 'death is not the end', GAE bootstraps through resets
    norm_rew: bool = True  # rewards divided by the running std of their discounted sum (no mean, no clip)
    norm_adv: bool = True  # advantages to mean 0, std 1, once per update over the whole batch
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 1e-4  # Adam, no gradient clipping
    clip_coef: float = 0.1
    ent_coef: float = 0.001
    vf_coef: float = 1.0  # multiplies 0.5 * MSE, as the reference's total loss does; no value clipping
    update_epochs: int = 3  # the paper's Figure 2 setting (its appendix: 6 for Mario scaling, 8 for the maze)
    num_minibatches: int = 8  # minibatches are whole env segments: 128 envs / 8 = 16 envs x 128 steps each


@dataclass
class ScaleConfig:
    """How much: the `scale` presets (paper, laptop, smoke) set these."""

    name: str = "paper"
    num_envs: int = 128
    num_steps: int = 128
    total_steps: int = 100_000_000  # agent steps (frames = steps * frame_skip)
    obs_norm_steps: int = 10_000  # random-agent steps for the observation mean and std


@dataclass
class TrackingConfig:
    # None: $MLFLOW_TRACKING_URI if set, else sqlite:///<cwd>/mlflow.db with artifacts in <cwd>/mlruns.
    # Never put a password here: see docs/operations.md, "Secrets" (MLflow's environment variables).
    uri: str | None = None
    experiment: str = "curiosity"
    # A trainer renews its lease on the run every lease_seconds / 4; one silent for lease_seconds counts
    # as dead, and a re-launched or requeued job takes the run over (docs/operations.md);
    # so a trainer that could not renew for lease_seconds (a server down that long) stops, its state in spool_dir.
    lease_seconds: float = 120.0
    # Past MLflow's own retries, an unreachable store does not stop training: metrics are buffered and
    # checkpoints go to spool_dir (a shared disk on a cluster) until it answers again, for at most
    # outage_minutes (on a server, at most lease_seconds); then the run stops with its state there, and
    # the same command resumes from it.
    outage_minutes: float = 30.0
    spool_dir: str = "~/.cache/curiosity/spool"


@dataclass
class VideoConfig:
    enabled: bool = True
    max_steps: int = 1000  # agent steps; at 15 fps (60 Hz / frame skip 4) about a minute


@dataclass
class Config:
    env: Any = MISSING  # an EnvConfig subclass, chosen by the `env` group
    feat: FeatConfig = field(default_factory=FeatConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:<n>
    precision: Precision = Precision.fp32
    tf32: bool = False  # TF32 convolutions and matmuls on Ampere+ GPUs; off: true fp32, as the reference ran
    threads: int = 0  # torch threads; 0: every core this process may use
    # Processes stepping the envs (threads, on Atari's vector env); -1: one per core (at most num_envs);
    # 0: in-process
    env_workers: int = -1
    env_lumps: int = 1  # groups of envs stepped in turn, so inference overlaps emulation (reference nlumps)
    # Start from another run's weights: a run id, a checkpoint file (.pt), or <env key>:<value>, the
    # finished run with this run's config but that env value (env.level:1-1: pre-trained on level 1-1).
    init_from: str | None = None
    checkpoint_minutes: float = 5.0  # 0: after every update
    progress: bool = True  # progress bar on a terminal; one log line per update otherwise
    dry_run: bool = False  # print what each job would do (env, feat, seed, run_key, MLflow state) and exit


def register_configs() -> None:
    """The schema of every key, and the paper's environments as the `paper_env` group, in Hydra's ConfigStore."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    cs.store(group="schema/env", name="atari", node=AtariConfig)
    cs.store(group="schema/env", name="mario", node=MarioConfig)
    cs.store(group="schema/env", name="pong2p", node=Pong2PConfig)
    cs.store(group="schema/env", name="maze", node=MazeConfig)
    cs.store(group="schema/env", name="juggling", node=JugglingConfig)
    cs.store(group="schema/env", name="ant", node=AntConfig)
    cs.store(group="schema/env", name="gym", node=GymConfig)
    if ATARI48.exists():  # beside conf/, as run.py is; a copy of the package without it has no paper_env group
        register_paper_envs(cs)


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


ATARI48 = Path(__file__).resolve().parent.parent / "conf" / "env" / "atari48.yaml"


def atari48_games() -> list[str]:
    from omegaconf import OmegaConf

    return [g.strip() for g in OmegaConf.load(ATARI48).hydra.sweeper.params["env.game"].split(",")]


def paper_envs() -> dict[str, tuple[str, dict]]:
    """Each of the paper's 54 environments: its name -> (env family, env values)."""
    return {**{game: ("atari", {"game": game}) for game in atari48_games()}, **PAPER_ENVS_BESIDE_ATARI}


def register_paper_envs(cs: ConfigStore) -> None:
    for name, (kind, env) in paper_envs().items():
        node = {"defaults": [{"override /env": kind}], "env": env, **PAPER_FAMILY_SETTINGS[kind]}
        cs.store(group="paper_env", name=name, node=node, package="_global_")


def to_plain(cfg: Any) -> dict:
    """The config as JSON-ready dicts (enums as their values)."""

    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, Enum):
            return value.value
        return value

    return plain(cfg)


def flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out
