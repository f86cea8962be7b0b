"""One training run, top to bottom: build or restore the state, then rollout -> learn -> log -> save.

Read with run.py (entry point), state.py (what a checkpoint holds), rollout.py (collection) and
ppo.py (`learn`: intrinsic reward, normalisation, advantages and the PPO epochs).
"""

from __future__ import annotations

import datetime
import logging
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from curiosity import process
from curiosity.algo.ppo import learn
from curiosity.algo.rollout import RolloutCollector
from curiosity.config import Config, PolicyKind, Precision, flatten, to_plain
from curiosity.envs import action_heads, env_fn, env_label, make_vec_env
from curiosity.process import available_cores, git_sha, redact
from curiosity.run.errors import Diverged, LeaseLost, Outcome, RunInProgress, StopSignals
from curiosity.run.finetune import initial_weights
from curiosity.run.saver import Saver, Spool, has_checkpoint, newest_checkpoint
from curiosity.run.state import TrainingState, build_state
from curiosity.run.store import RunState, lookup_run, share_with_sweep
from curiosity.run.tracker import Tracker
from curiosity.run.video import record_video
from curiosity.schema import (
    AGENT_TAG,
    CONFIG_ARTIFACT,
    CORES_TAG,
    ENV_FAMILY_TAG,
    ENV_TAG,
    EXT_RETURN_BEST,
    EXT_RETURN_MEAN,
    EXT_ROLLOUT_REWARD,
    FEAT_TAG,
    GIT_SHA_TAG,
    HARDWARE_TAG,
    INT_REWARD_MEAN,
    MALLOC_TAG,
    MUST_BE_FINITE,
    PERF_ENV_S,
    PERF_ROLLOUT_S,
    PERF_SPS,
    SCALE_TAG,
    SEED_TAG,
    VIDEO_ARTIFACT,
    dashboard,
    run_key,
    tracking_uri,
)

log = logging.getLogger(__name__)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)  # config validation has checked that a cuda device exists


def set_tf32(allowed: bool) -> None:
    """TF32 (10-bit mantissa) inside fp32 convolutions and matmuls on Ampere+ GPUs. PyTorch allows it
    for cuDNN convolutions by default; the reference ran in true fp32, so we turn it off unless asked."""
    mode = "tf32" if allowed else "ieee"
    conv = getattr(torch.backends.cudnn, "conv", None)
    if conv is not None and hasattr(conv, "fp32_precision"):  # torch >= 2.9
        conv.fp32_precision = mode
        torch.backends.cuda.matmul.fp32_precision = mode
    else:
        torch.backends.cudnn.allow_tf32 = allowed
        torch.backends.cuda.matmul.allow_tf32 = allowed


def slow_bf16(precision: Precision, device: torch.device) -> str | None:
    """Why precision=bf16 would be slow here, or None. oneDNN has bf16 kernels for AVX-512 and AMX CPUs
    only; elsewhere (AVX2) bf16 convolutions take a fallback path (measured: docs/measurements.md)."""
    if precision != Precision.bf16 or device.type != "cpu" or torch.ops.mkldnn._is_mkldnn_bf16_supported():
        return None
    isa = torch.backends.cpu.get_cpu_capability()
    return (
        f"precision=bf16 on a CPU without bf16 kernels in oneDNN ({isa}; they need AVX-512, best with AMX): "
        "bf16 convolutions take a slow fallback path (the policy's forward and backward 18x slower than in fp32 "
        "on an AVX2 EPYC). Training goes on as asked; precision=fp32 is faster on this machine"
    )


def env_seeds(seed: int, start_update: int, num_envs: int) -> list[int]:
    """Independent seeds per env; a resumed run gets new ones so it does not replay its first episodes."""
    return [int(s) for s in np.random.SeedSequence([seed, start_update]).generate_state(num_envs)]


def train(cfg: Config, parent_run_id: str | None = None) -> Outcome:
    """Train one run to its budget (a child of `parent_run_id` if new). Returns FINISHED or ALREADY_FINISHED.

    Everything that can fail on the config's account (the env, init_from, the observation
    statistics) happens before the run exists in the store.
    """
    key = run_key(cfg)
    uri = tracking_uri(cfg.tracking)
    found, run = lookup_run(uri, cfg.tracking.experiment, key)
    if found == RunState.FINISHED:
        log.info("run_key %s already finished; nothing to do", key)
        share_with_sweep(uri, cfg.tracking.experiment, key, parent_run_id)
        return Outcome.ALREADY_FINISHED
    # A run that saved a checkpoint resumes from it, which brings its observation statistics; any other
    # (new, or dead before its first checkpoint) starts afresh and measures them.
    resume = found == RunState.RESUMABLE and has_checkpoint(run, Spool(cfg.tracking.spool_dir, run.info.run_id))
    torch.set_num_threads(cfg.threads or available_cores())
    device = resolve_device(cfg.device)
    set_tf32(cfg.tf32)
    if (why := slow_bf16(cfg.precision, device)) is not None:
        log.warning("%s", why)
    probe = env_fn(cfg.env)()
    obs_shape, heads = probe.observation_space.shape, action_heads(probe)
    probe.close()
    init = initial_weights(cfg, uri) if cfg.init_from else None
    state = build_state(cfg, obs_shape, heads, device, obs_stats=not resume, init=init)

    learning = cfg.agent.policy == PolicyKind.ppo
    label, feat = env_label(cfg.env), cfg.feat.kind if learning else "none"
    hardware = torch.cuda.get_device_name(device) if device.type == "cuda" else device.type
    tags = {ENV_TAG: label, ENV_FAMILY_TAG: cfg.env.kind, FEAT_TAG: feat, AGENT_TAG: cfg.agent.name,
            SCALE_TAG: cfg.scale.name, SEED_TAG: str(cfg.seed), GIT_SHA_TAG: git_sha(), HARDWARE_TAG: hardware,
            CORES_TAG: str(torch.get_num_threads()), MALLOC_TAG: process.MALLOC}  # fmt: skip
    name = f"{label}-{feat if learning else cfg.agent.name}-s{cfg.seed}"
    with Tracker.open(cfg.tracking, key, name, tags, parent_run_id) as tracker, StopSignals() as signals:
        log.info("MLflow store %s (run %s, run_key %s)", tracker.uri, tracker.run_id, key)
        log.info("dashboard: %s", dashboard(tracker.uri, tracker.experiment_id))
        if tracker.state == RunState.FINISHED:
            share_with_sweep(uri, cfg.tracking.experiment, key, parent_run_id)
            return Outcome.ALREADY_FINISHED
        ckpt = newest_checkpoint(tracker, Spool(cfg.tracking.spool_dir, tracker.run_id))
        if ckpt is None and resume:  # only a launch beside this one could have changed the run since
            raise RunInProgress(f"run {tracker.run_id} changed while this launch opened it; launch again")
        if ckpt is not None:
            state.load_state_dict(ckpt, device)
            last = tracker.last_logged_step()  # rows saved with the checkpoint but not yet in MLflow
            tracker.log_rows([row for row in state.curve if row["step"] > last])
            log.info(
                "resumed from update %d (%d agent steps)", state.update, state.curve[-1]["step"] if state.curve else 0
            )
        else:
            start_run(cfg, tracker, init)
        del ckpt
        run_loop(cfg, state, tracker, device, signals)
        if cfg.video.enabled and learning:
            log_video(cfg, state, tracker, device)
        tracker.finish()
    log.info("%s", finished_line(name, tracker, state))
    return Outcome.FINISHED


def finished_line(name: str, tracker: Tracker, state: TrainingState) -> str:
    """The run's last line: what was trained, how well, for how long, and where to see it."""
    scored = [row for row in state.curve if EXT_RETURN_MEAN in row]
    score = (f"final return {scored[-1][EXT_RETURN_MEAN]:.2f}, best {scored[-1][EXT_RETURN_BEST]:.2f}"
             if scored else "no episode finished")  # fmt: skip
    took = datetime.timedelta(seconds=round(state.elapsed_s))
    page = dashboard(tracker.uri, tracker.experiment_id, tracker.run_id)
    return f"finished {name} (run {tracker.run_id}): {score}, {took} of training; dashboard: {page}"


def start_run(cfg: Config, tracker: Tracker, init: tuple[dict, str] | None) -> None:
    # The store this run used, wherever it came from (tracking.uri, MLFLOW_TRACKING_URI or the default).
    tracker.log_params(flatten(to_plain(cfg)) | {"tracking.uri": tracker.uri})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / CONFIG_ARTIFACT
        path.write_text(redact(OmegaConf.to_yaml(OmegaConf.create(to_plain(cfg)))))
        tracker.log_artifact(path)
    if init is not None:
        tracker.set_tags({"init_from_run": init[1]})
        log.info("initialised from %s (%s)", cfg.init_from, init[1])


def run_loop(cfg: Config, state: TrainingState, tracker: Tracker, device: torch.device, signals: StopSignals) -> None:
    """Updates until the budget: collect -> learn -> check -> log -> maybe save.

    Whatever stops the loop early (a signal, divergence, a crash) saves the last completed update
    first, so at most the update in progress is lost.
    """
    batch = cfg.scale.num_envs * cfg.scale.num_steps
    num_updates = math.ceil(cfg.scale.total_steps / batch)
    seeds = env_seeds(cfg.seed, state.update, cfg.scale.num_envs)
    env_groups = [make_vec_env(cfg.env, [int(s) for s in part], cfg.env_workers)
                  for part in np.array_split(seeds, cfg.env_groups)]  # fmt: skip
    saver = Saver(tracker, state, cfg)
    bar = progress_bar(cfg, state.update * batch, num_updates * batch)
    try:
        collector = RolloutCollector(env_groups, cfg.scale.num_steps, device)
        for update in range(state.update + 1, num_updates + 1):
            start = time.perf_counter()
            rollout = collector.collect(state.agent)
            rollout_s = time.perf_counter() - start
            learner = state.learner()  # None for the random agent, which learns nothing
            metrics = {} if learner is None else learn(learner.agent, learner.optimizer, learner.reward_norm, rollout,
                                                         cfg.agent, state.rng)  # fmt: skip
            seconds = time.perf_counter() - start
            check_finite(state, metrics, update)
            state.update, state.elapsed_s = update, state.elapsed_s + seconds
            steps = update * batch
            row = {"update": update, "step": steps, "frames": steps * cfg.env.frame_skip,
                   "time_s": state.elapsed_s, **state.episodes.add(rollout.episodes),
                   EXT_ROLLOUT_REWARD: rollout.ext_rewards.sum(1).mean().item(), **metrics,
                   PERF_SPS: batch / seconds, PERF_ROLLOUT_S: rollout_s,
                   PERF_ENV_S: rollout.env_seconds}  # fmt: skip
            state.curve.append(row)
            saver.completed(final=update == num_updates)
            report(bar, row, batch)
            saver.check_lease()
            signals.check()
        saver.wait_for_store()
    except LeaseLost:
        raise  # its state is in the spool; the store's run may be another launch's now
    except BaseException:
        saver.save_last_good()
        raise
    finally:
        bar.close()
        for envs in env_groups:
            envs.close()


def check_finite(state: TrainingState, metrics: dict[str, float], update: int) -> None:
    """Raise Diverged naming every non-finite loss, reward or normaliser, or the parameters, of this update."""
    bad = [f"{k}={metrics[k]}" for k in MUST_BE_FINITE if k in metrics and not math.isfinite(metrics[k])]
    if state.learning:
        broken = [name for name, p in state.agent.named_parameters() if not torch.isfinite(p).all()]
        if broken:
            bad.append(f"{len(broken)} parameter tensors (first: {broken[0]})")
    if bad:
        raise Diverged(
            f"diverged at update {update}: {', '.join(bad)} is not finite; the checkpoint of update "
            f"{update - 1} is kept (re-launching resumes from it)"
        )


def log_video(cfg: Config, state: TrainingState, tracker: Tracker, device: torch.device) -> None:
    learner = state.learner()
    assert learner is not None, "only a learning agent is filmed"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / Path(VIDEO_ARTIFACT).name
        info = record_video(learner.agent, cfg.env, path, cfg.video.max_steps, cfg.seed, device)
        tracker.log_artifact(path, str(Path(VIDEO_ARTIFACT).parent))
    log.info("gameplay video: %d steps, return %.1f (artifact %s)", info["steps"], info["return"], VIDEO_ARTIFACT)


def progress_bar(cfg: Config, initial: int, total: int) -> tqdm:
    disable = not (cfg.progress and sys.stderr.isatty())
    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True, disable=disable)


def report(bar: tqdm, row: dict, batch: int) -> None:
    ret = row.get(EXT_RETURN_MEAN, float("nan"))
    int_rew = row.get(INT_REWARD_MEAN, float("nan"))
    if bar.disable:
        log.info("update %d  steps %d  sps %.0f  ext return %.2f  int reward %.4g",
                 row["update"], row["step"], row[PERF_SPS], ret, int_rew)  # fmt: skip
    else:
        bar.set_postfix(sps=f"{row[PERF_SPS]:.0f}", ext_ret=f"{ret:.2f}", int_rew=f"{int_rew:.3g}")
        bar.update(batch)
