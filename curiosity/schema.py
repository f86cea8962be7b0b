"""The run schema: what a run is called in MLflow and what it records there.

Trainer, tracking, sweep and analysis all name tags, metrics and artifacts through this module, so
the README's schema table, the code that writes a run and the code that reads it cannot drift apart.
It imports nothing heavier than the config.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from pathlib import Path

from curiosity.config import Config, PolicyKind, TrackingConfig, to_plain

# -- tags ------------------------------------------------------------------------------------------
RUN_KEY_TAG = "run_key"  # the experiment identity (run_key below): one MLflow run per value
CHECKPOINT_TAG = "checkpoint"  # artifact path of the newest verified checkpoint
CHECKPOINT_SHA_TAG = "checkpoint_sha256"  # its content hash, checked before it is loaded
PREVIOUS_CHECKPOINT_TAG = "checkpoint_previous"  # the one before it, kept as the fallback
PREVIOUS_SHA_TAG = "checkpoint_previous_sha256"
LEASE_TAG = "lease"  # host:pid:token of the process training the run
LEASE_EXPIRES_TAG = "lease_expires"  # unix time after which a silent holder counts as dead
ERROR_TAG = "error"  # why a run FAILED; cleared when it later finishes
STOP_REASON_TAG = "stop_reason"  # why a run stopped early and resumably (a signal, an outage)
SWEEP_TAG = "sweep"  # the sweep's name, on the parent and on every child
SWEEP_KEY_TAG = "sweep_key"
IS_SWEEP_TAG = "is_sweep"
PARENT_TAG = "mlflow.parentRunId"
# On a finished run that a later sweep found already done (the maze sweep's cells that the noisy-TV
# sweep shares): that sweep's parent run id, one tag per sweep; its analysis counts the run as its own.
ALSO_IN_SWEEP_TAG = "also_in_sweep.{}"
HARDWARE_TAG = "hardware"  # where a run trained: "cpu", or the GPU's name; dry runs price grids by it
CORES_TAG = "cores"  # the CPU cores it was given (its torch threads)
MALLOC_TAG = "malloc"  # curiosity.process.MALLOC: "retain" when freed memory was kept (faster on CPU, more memory)

# -- metrics and artifacts -------------------------------------------------------------------------
ALWAYS_LOGGED = "perf/sps"  # present at every step: the highest step logged is read from it
CURVE_INDEX = ("update", "step", "frames", "time_s")  # curve-row columns that index a row rather than measure
CURVE_ARTIFACT = "curves/curve.csv"
CONFIG_ARTIFACT = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "checkpoint-{:07d}.pt"
VIDEO_ARTIFACT = "video/agent.mp4"
# Quantities that must stay finite: one that does not means the run diverged (trainer.check_finite).
MUST_BE_FINITE = (
    "int/reward_mean", "int/reward_std", "int/norm_std", "feat/variance", "loss/policy", "loss/value",
    "loss/entropy", "loss/aux", "loss/dynamics", "loss/total", "ppo/adv_mean", "ppo/return_mean",
)  # fmt: skip

# -- run identity ----------------------------------------------------------------------------------
# Keys that change how a run executes or where it is recorded, never what it learns: they stay out
# of the run key, so the same experiment resumes on another device or with another worker count.
VOLATILE_KEYS = (
    "tracking", "video", "device", "threads", "env_workers", "env_lumps", "checkpoint_minutes", "progress", "dry_run"
)  # fmt: skip

# Every key the run key hashed when this rule was introduced (v0.1: Atari, Mario, two-player Pong).
# A key added since is hashed only when its value differs from its default, so adding an option
# never re-keys (and so re-trains) the runs made before it. tests/test_config.py pins known keys.
KEYED_SINCE_V1 = frozenset(
    [f"agent.{k}" for k in ("clip_coef", "ent_coef", "ext_coeff", "gae_lambda", "gamma", "int_coeff", "lr",
                            "name", "norm_adv", "norm_rew", "num_minibatches", "policy", "update_epochs",
                            "use_dones", "vf_coef")]
    + [f"env.{k}" for k in ("frame_skip", "game", "kind", "level", "max_episode_steps", "noop_max", "sticky_actions")]
    + [f"feat.{k}" for k in ("batchnorm", "dim", "kind", "layernorm", "spherical")]
    + [f"scale.{k}" for k in ("name", "num_envs", "num_steps", "obs_norm_steps", "total_steps")]
    + ["init_from", "precision", "seed"]
)  # fmt: skip


def _drop_new_defaults(data: dict, defaults: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        path = prefix + key
        default = defaults.get(key) if isinstance(defaults, dict) else None
        if isinstance(value, dict):
            out[key] = _drop_new_defaults(value, default or {}, path + ".")
        elif path in KEYED_SINCE_V1 or key not in defaults or value != default:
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
    data = _drop_new_defaults(data, _defaults(cfg))
    if cfg.agent.policy == PolicyKind.random:
        data = {"env": data["env"], "scale": data["scale"], "seed": data["seed"], "agent": data["agent"]["name"]}
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# -- where runs live, and what never leaves them ---------------------------------------------------
def tracking_uri(cfg: TrackingConfig) -> str:
    uri = os.environ.get("MLFLOW_TRACKING_URI") or cfg.uri
    return uri or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def dashboard(uri: str, experiment_id: str) -> str:
    """How to see an experiment's runs. The link names the runs table: MLflow 3's UI opens a first-time
    browser on an experiment's GenAI page, whatever its `mlflow.experimentKind` tag (the choice lives
    in the browser's localStorage; MLflow issue 24498)."""
    page = f"#/experiments/{experiment_id}/runs"
    if uri.startswith(("http://", "https://")):
        return f"{redact(uri).rstrip('/')}/{page}"
    return f"mlflow ui --backend-store-uri {redact(uri)}, then open http://127.0.0.1:5000/{page}"


# Also as Hydra writes overrides, with ':' escaped: http\://user\:password@host.
_CREDENTIALS = re.compile(
    r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*\\?://)(?P<user>[^:/@\s\\]*)(?P<sep>\\?:)(?P<secret>[^@\s]+)@"
)
_SECRET_PARAMS = re.compile(r"(?i)\b(?P<key>password|passwd|pwd|token|secret|api_key)=(?P<secret>[^&\s'\"]+)")


def redact(text: str) -> str:
    """`text` with every URI password (scheme://user:***@host) and password/token query value masked."""
    text = _CREDENTIALS.sub(r"\g<scheme>\g<user>\g<sep>***@", text)
    return _SECRET_PARAMS.sub(r"\g<key>=***", text)
