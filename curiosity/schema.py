"""The run schema: what a run is called in MLflow and what it records there.

The trainer, the tracking code, the sweep, the env families, the analysis and the benchmarks all
name tags, metrics and artifacts through this module (tests/test_schema.py), so the code that writes
a run, the code that reads it and docs/schema.md (its tables generated from this file, each name's
comment its meaning) cannot drift apart. It imports nothing heavier than the config.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

from curiosity.config import Config, PolicyKind, TrackingConfig, to_plain
from curiosity.process import redact

# -- tags ------------------------------------------------------------------------------------------
# What a run is: the analysis groups runs by these (tables, figures, the grid's cells).
ENV_TAG = "env"  # the env's label: the Atari game, Mario-<level>, Pong2P, Maze, ...
ENV_FAMILY_TAG = "env_family"  # the env group: atari, mario, pong2p, maze, juggling, ant, gym
FEAT_TAG = "feat"  # the feature space (rf, idf, vae, pixels), "none" for the random agent
AGENT_TAG = "agent"  # the agent config's name: curiosity, extrinsic, ext_int, random
SCALE_TAG = "scale"  # the scale config's name: smoke, laptop, paper, ...
SEED_TAG = "seed"  # the run's seed
GIT_SHA_TAG = "git_sha"  # the code that trained it (`-dirty` when tracked files had changed)
RUN_KEY_TAG = "run_key"  # the experiment identity (`run_key()` below): one MLflow run per value
# Where it trained: dry runs price grids by these.
HARDWARE_TAG = "hardware"  # where it trained: "cpu", or the GPU's name
CORES_TAG = "cores"  # the CPU cores it was given (its torch threads)
MALLOC_TAG = "malloc"  # curiosity.process.MALLOC: "retain" when freed memory was kept (faster on CPU, more memory)
# Its state: checkpoints, the lease, how it stopped.
CHECKPOINT_TAG = "checkpoint"  # artifact path of the newest verified checkpoint
CHECKPOINT_SHA_TAG = "checkpoint_sha256"  # its content hash, checked before it is loaded
PREVIOUS_CHECKPOINT_TAG = "checkpoint_previous"  # the one before it, kept as the fallback
PREVIOUS_SHA_TAG = "checkpoint_previous_sha256"  # and its hash
LEASE_TAG = "lease"  # host:pid:token of the process training the run
LEASE_EXPIRES_TAG = "lease_expires"  # unix time after which a silent holder counts as dead
ERROR_TAG = "error"  # why a run FAILED; cleared when it later finishes
STOP_REASON_TAG = "stop_reason"  # why a run stopped early and resumably (a signal, an outage)
# Sweeps: the parent run and its children.
SWEEP_TAG = "sweep"  # the sweep's name, on the parent and on every child
SWEEP_KEY_TAG = "sweep_key"  # a hash of the sweep's config and overrides: how a re-launch finds its parent run
IS_SWEEP_TAG = "is_sweep"  # "true" on a sweep's parent run
OVERRIDES_TAG = "overrides"  # the parent's command-line overrides
SWEEPER_PARAMS_TAG = "sweeper_params"  # the parent's sweeper params (env=atari48, a sweep file), as JSON
PARENT_TAG = "mlflow.parentRunId"  # on each job's run: its sweep's parent run
NOTE_TAG = "mlflow.note.content"  # the run's description on the dashboard
PARENT_RUN_ENV = "CURIOSITY_PARENT_RUN_ID"  # the environment variable the sweep callback sets to its parent run
EXPERIMENT_TAGS = {"mlflow.experimentKind": "custom_model_development"}  # MLflow 3: model training, not GenAI
# On a finished run that a later sweep found already done (the maze sweep's cells that the noisy-TV
# sweep shares): that sweep's parent run id, one tag per sweep; its analysis counts the run as its own.
ALSO_IN_SWEEP_TAG = "also_in_sweep.{}"

# -- params: the resolved config, flattened (`agent.lr`, ...), and how the run was trained -----------
WORLD_SIZE_PARAM = "distributed.world_size"  # the ranks (processes) that trained it together
ENVS_PER_RANK_PARAM = "distributed.envs_per_rank"  # the envs each rank stepped (scale.num_envs / world size)

# -- metrics: each update's row of the curve, logged at step = agent steps so far -----------------
# What learn() returns (curiosity/algo/ppo.py; tests/algo/test_ppo.py checks it returns exactly these).
INT_REWARD_MEAN = "int/reward_mean"  # intrinsic reward (dynamics error) of this rollout, before normalisation
INT_REWARD_STD = "int/reward_std"  # its standard deviation
INT_NORM_STD = "int/norm_std"  # the running std the reward is divided by
FEAT_VARIANCE = "feat/variance"  # variance of the features over this rollout, averaged over feature dims
LOSS_POLICY = "loss/policy"  # each loss: its mean over all minibatches of the update
LOSS_VALUE = "loss/value"
LOSS_ENTROPY = "loss/entropy"
LOSS_AUX = "loss/aux"  # the feature space's own loss: IDF's NLL, the VAE's negative ELBO, 0 for rf and pixels
LOSS_DYNAMICS = "loss/dynamics"  # the forward model's loss
LOSS_TOTAL = "loss/total"  # what is minimised: policy - ent_coef x entropy + vf_coef x value + aux + dynamics
PPO_ADV_MEAN = "ppo/adv_mean"  # mean advantage, before normalisation
PPO_RETURN_MEAN = "ppo/return_mean"  # mean return (advantage + value)
PPO_APPROX_KL = "ppo/approx_kl"  # PPO diagnostics
PPO_CLIPFRAC = "ppo/clipfrac"
PPO_EXPLAINED_VARIANCE = "ppo/explained_variance"
PERF_REWARD_S = "perf/reward_s"  # seconds of the reward pass (with normalisation and GAE)
PERF_UPDATE_S = "perf/update_s"  # seconds of the PPO epochs
# A quantity of these that is not finite means the run diverged (trainer.check_finite); the others
# learn() returns may be undefined without anything being wrong (explained variance of constant
# returns) or are timings.
MUST_BE_FINITE = (INT_REWARD_MEAN, INT_REWARD_STD, INT_NORM_STD, FEAT_VARIANCE, LOSS_POLICY, LOSS_VALUE,
                  LOSS_ENTROPY, LOSS_AUX, LOSS_DYNAMICS, LOSS_TOTAL, PPO_ADV_MEAN, PPO_RETURN_MEAN)  # fmt: skip
LEARN_METRICS = (*MUST_BE_FINITE, PPO_APPROX_KL, PPO_CLIPFRAC, PPO_EXPLAINED_VARIANCE, PERF_REWARD_S, PERF_UPDATE_S)
# The trainer's, around learn() (the random agent logs these, the episodes' and the extras).
PERF_SPS = "perf/sps"  # agent steps per second of this update (rollout + reward + optimisation)
PERF_ROLLOUT_S = "perf/rollout_s"  # seconds of the rollout
PERF_ENV_S = "perf/env_s"  # of which the envs' stepping
EXT_ROLLOUT_REWARD = "ext/rollout_reward"  # raw reward per env in this rollout (Juggling: bounces per env)
ALWAYS_LOGGED = PERF_SPS  # present at every step: the highest step logged is read from it
# Episodes (curiosity/run/episodes.py): the extrinsic return is measured, never trained on.
EXT_RETURN_MEAN = "ext/return_mean"  # mean raw (unclipped) game score of the last 100 episodes: the tables' metric
EXT_RETURN_RECENT = "ext/return_recent"  # mean raw score of the episodes that ended in this update (absent if none)
EXT_RETURN_BEST = "ext/return_best"  # best raw episode score so far
EXT_LENGTH_MEAN = "ext/length_mean"  # mean length, in agent steps, of the last 100 episodes
EXT_EPISODES = "ext/episodes"  # episodes finished so far
# An env family's episode extras (info["episode_extra"] at an episode's end), logged as env/<extra>:
# a list-valued one as the size of its union over the run, a number as its mean over the last 100 episodes.
# Only these are logged (EPISODE_EXTRAS): an episode's record carries other keys too (the env's index).
VISITED_ROOMS = "visited_rooms"  # Montezuma's Revenge and the 3-D maze: rooms visited so far, over all episodes
LEVELS = "levels"  # Super Mario Bros: distinct levels reached so far, over all episodes
SUCCESS = "success"  # the 3-D maze: share of episodes that reached the goal (= ext/return_mean there)
ROOMS_PER_EPISODE = "rooms_per_episode"  # the 3-D maze: rooms (of 9) entered per episode
TV_PRESSES = "tv_presses"  # the 3-D maze with the TV: channel changes per episode
BOUNCES = "bounces"  # Juggling: bounces on the paddle per episode (= ext/return_mean there)
BALLS_LOST = "balls_lost"  # Juggling: balls lost per episode
DISTANCE = "distance"  # the Ant: progress along the track (+x, metres) per episode
DISPLACEMENT = "displacement"  # the Ant: distance from the start in any direction per episode
EPISODE_EXTRAS = (VISITED_ROOMS, LEVELS, SUCCESS, ROOMS_PER_EPISODE, TV_PRESSES, BOUNCES, BALLS_LOST, DISTANCE,
                  DISPLACEMENT)  # fmt: skip
ENV_METRIC = "env/{}"


def env_metric(extra: str) -> str:
    return ENV_METRIC.format(extra)


# -- artifacts -------------------------------------------------------------------------------------
CURVE_INDEX = ("update", "step", "frames", "time_s")  # curve-row columns that index a row rather than measure
CURVE_ARTIFACT = "curves/curve.csv"  # the learning curve: one row per update, CURVE_INDEX and every metric
CONFIG_ARTIFACT = "config.yaml"  # the resolved config
CHECKPOINT_DIR = "checkpoints"  # the newest checkpoint and the previous one
CHECKPOINT_NAME = "checkpoint-{:07d}.pt"  # of the update it was saved after
VIDEO_ARTIFACT = "video/agent.mp4"  # gameplay of the trained agent at the end (video.max_steps agent steps)

# -- run identity ----------------------------------------------------------------------------------
# Keys that change how a run executes or where it is recorded, never what it learns: they stay out
# of the run key, so the same experiment resumes on another device or with another worker count.
# The world size is one of them: the envs, their seeds, the batch and every statistic of the update
# are the same on 1 rank or N; what differs is the random stream actions are sampled from (a rank's
# seed is seed + 1000 * rank, as the reference's) and the partial sums' order (docs/distributed.md).
VOLATILE_KEYS = (
    "tracking", "video", "device", "threads", "env_workers", "env_groups", "checkpoint_minutes", "progress", "dry_run",
    "distributed",
)  # fmt: skip

# Every key the run key hashed when this rule was introduced (v0.1: Atari, Mario, two-player Pong).
# A key added since is hashed only when its value differs from its default, so adding an option
# never re-keys (and so re-trains) the runs made before it. tests/test_schema.py pins known keys.
KEYED_SINCE_V1 = frozenset(
    [f"agent.{k}" for k in ("clip_coef", "ent_coef", "ext_coeff", "gae_lambda", "gamma", "int_coeff", "lr",
                            "name", "norm_adv", "norm_rew", "num_minibatches", "policy", "update_epochs",
                            "use_dones", "vf_coef")]
    + [f"env.{k}" for k in ("frame_skip", "game", "kind", "level", "max_episode_steps", "noop_max", "sticky_actions")]
    + [f"feat.{k}" for k in ("batchnorm", "dim", "kind", "layernorm", "spherical")]
    + [f"scale.{k}" for k in ("name", "num_envs", "num_steps", "obs_norm_steps", "total_steps")]
    + ["init_from", "precision", "seed"]
)  # fmt: skip


# A key added since whose default changes what runs train on: hashed unless it has the value that
# gives the old behaviour. Every run before env.backend stepped the Python path, so
# env.backend=python keeps their keys, and its default (auto: ale-py's vector env, other frames) keys
# runs anew rather than resuming or skipping a run of the other frames.
KEYED_UNLESS = {"env.backend": "python"}


# Keys of the frozen set that a family gained later: env.frame_skip became a key of every family after
# Juggling and the Ant were made without one. For those families it is a new key like any other.
GAINED_LATER = {"juggling": frozenset({"env.frame_skip"}), "ant": frozenset({"env.frame_skip"})}


def _drop_new_defaults(data: dict, defaults: dict, keyed: frozenset[str], prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        path = prefix + key
        default = defaults.get(key) if isinstance(defaults, dict) else None
        if isinstance(value, dict):
            out[key] = _drop_new_defaults(value, default or {}, keyed, path + ".")
        elif path in keyed or key not in defaults or value != KEYED_UNLESS.get(path, default):
            out[key] = value
    return out


def _defaults(cfg: Config) -> dict:
    """The schema's default of every key of `cfg`, each section of its own (sub)class."""
    defaults = to_plain(type(cfg)())
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            defaults[f.name] = to_plain(type(value)())
    return defaults


def run_key(cfg: Config) -> str:
    """A short hash of everything that defines the experiment (the resolved config minus VOLATILE_KEYS).

    A random agent learns nothing, so only the env, the budget and the seed define it: one random
    baseline per game and seed, whichever feat or PPO setting a sweep crosses it with.
    """
    data = to_plain(cfg)
    for key in VOLATILE_KEYS:
        data.pop(key, None)
    data = _drop_new_defaults(data, _defaults(cfg), KEYED_SINCE_V1 - GAINED_LATER.get(cfg.env.kind, frozenset()))
    if cfg.agent.policy == PolicyKind.random:
        data = {"env": data["env"], "scale": data["scale"], "seed": data["seed"], "agent": data["agent"]["name"]}
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# -- where runs live, and what never leaves them ---------------------------------------------------
def tracking_uri(cfg: TrackingConfig) -> str:
    uri = os.environ.get("MLFLOW_TRACKING_URI") or cfg.uri
    return uri or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def dashboard(uri: str, experiment_id: str, run_id: str | None = None) -> str:
    """How to see an experiment's runs (or one run's page). The link names the runs table: MLflow 3's UI
    opens a first-time browser on an experiment's GenAI page, whatever its `mlflow.experimentKind` tag
    (the choice lives in the browser's localStorage; MLflow issue 24498)."""
    page = f"#/experiments/{experiment_id}/runs" + (f"/{run_id}" if run_id else "")
    if uri.startswith(("http://", "https://")):
        return f"{redact(uri).rstrip('/')}/{page}"
    return f"mlflow ui --backend-store-uri {redact(uri)}, then open http://127.0.0.1:5000/{page}"
