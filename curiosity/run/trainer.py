"""One training run, top to bottom: build or restore the state, then rollout -> learn -> log -> save.

Read with run.py (entry point), state.py (what a checkpoint holds), rollout.py (collection) and
ppo.py (`learn`: intrinsic reward, normalisation, advantages and the PPO epochs).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
import time
from pathlib import Path
from typing import cast

import numpy as np
import torch
from omegaconf import OmegaConf

from curiosity import process
from curiosity.algo.ppo import learn
from curiosity.algo.rollout import RolloutCollector
from curiosity.algo.world import World
from curiosity.config import Config, ConfigError, PolicyKind, flatten, to_plain
from curiosity.envs import action_heads, env_fn, env_label, make_vec_env
from curiosity.process import available_cores, git_sha, redact
from curiosity.run.device import resolve_device, set_tf32, slow_bf16
from curiosity.run.distributed import join, leader_does, leave, spawn
from curiosity.run.errors import Diverged, LeaseLost, Outcome, Preempted, RunInProgress, StopSignals
from curiosity.run.finetune import initial_weights
from curiosity.run.lease import bound_store_requests
from curiosity.run.progress import finished_line, progress_bar, report
from curiosity.run.saver import Saver, Spool, has_checkpoint, newest_checkpoint
from curiosity.run.state import TrainingState, build_state, obs_stats
from curiosity.run.store import RunState, lookup_run, share_with_sweep
from curiosity.run.tracker import Tracker
from curiosity.run.video import record_video
from curiosity.schema import (
    AGENT_TAG,
    CONFIG_ARTIFACT,
    CORES_TAG,
    ENV_FAMILY_TAG,
    ENV_TAG,
    ENVS_PER_RANK_PARAM,
    EXT_ROLLOUT_REWARD,
    FEAT_TAG,
    GIT_SHA_TAG,
    HARDWARE_TAG,
    MALLOC_TAG,
    MUST_BE_FINITE,
    PERF_ENV_S,
    PERF_ROLLOUT_S,
    PERF_SPS,
    SCALE_TAG,
    SEED_TAG,
    VIDEO_ARTIFACT,
    WORLD_SIZE_PARAM,
    dashboard,
    run_key,
    tracking_uri,
)

log = logging.getLogger(__name__)


def env_seeds(seed: int, start_update: int, num_envs: int) -> list[int]:
    """Independent seeds per env; a resumed run gets new ones so it does not replay its first episodes."""
    return [int(s) for s in np.random.SeedSequence([seed, start_update]).generate_state(num_envs)]


def train(cfg: Config, parent_run_id: str | None = None) -> Outcome:
    """Train one run to its budget (a child of `parent_run_id` if new). Returns FINISHED or ALREADY_FINISHED.

    On several processes (torchrun, srun, distributed.procs: curiosity/run/distributed.py) each is a
    rank of the one run: rank 0 alone reads and writes the store and decides; the others follow it.
    """
    if cfg.distributed.procs > 1:
        return spawn(cfg, parent_run_id, train)  # each process it starts calls train() as one rank
    world = join(cfg)
    try:
        return train_rank(cfg, parent_run_id, world)
    finally:
        leave(world)


def train_rank(cfg: Config, parent_run_id: str | None, world: World) -> Outcome:
    """Everything that can fail on the config's account (the env, init_from, the observation statistics)
    happens before the run exists in the store."""
    key, uri = run_key(cfg), tracking_uri(cfg.tracking)
    found, resume = leader_does(world, lambda: look_up(cfg, uri, key, parent_run_id, world), share=True)
    if found == RunState.FINISHED:
        return Outcome.ALREADY_FINISHED
    torch.set_num_threads(cfg.threads or available_cores())
    device = resolve_device(cfg.device, int(os.environ.get("LOCAL_RANK", 0)))
    set_tf32(cfg.tf32)
    if world.leader and (why := slow_bf16(cfg.precision, device)) is not None:
        log.warning("%s", why)
    probe = env_fn(cfg.env)()
    obs_shape, heads = probe.observation_space.shape, action_heads(probe)
    probe.close()
    init = leader_does(world, lambda: initial_weights(cfg, uri) if cfg.init_from else None, share=True)
    learning = cfg.agent.policy == PolicyKind.ppo
    measure = learning and not resume and init is None  # a checkpoint or init_from's weights bring their own
    stats = leader_does(world, lambda: obs_stats(cfg), share=True) if measure else None
    state = build_state(cfg, obs_shape, heads, device, stats, init, world.rank)
    world.broadcast_module(state.agent)  # rank 0's initial weights everywhere (the reference's bcast_tf_vars_from_root)

    label, feat = env_label(cfg.env), cfg.feat.kind if learning else "none"
    hardware = torch.cuda.get_device_name(device) if device.type == "cuda" else device.type
    tags = {ENV_TAG: label, ENV_FAMILY_TAG: cfg.env.kind, FEAT_TAG: feat, AGENT_TAG: cfg.agent.name,
            SCALE_TAG: cfg.scale.name, SEED_TAG: str(cfg.seed), GIT_SHA_TAG: git_sha(), HARDWARE_TAG: hardware,
            CORES_TAG: str(torch.get_num_threads() * world.size), MALLOC_TAG: process.MALLOC}  # fmt: skip
    name = f"{label}-{feat if learning else cfg.agent.name}-s{cfg.seed}"
    tracker = leader_does(world, lambda: Tracker.open(cfg.tracking, key, name, tags, parent_run_id))  # rank 0's
    ours = cast(Tracker, tracker)  # in what rank 0 alone calls
    with tracker or contextlib.nullcontext(), StopSignals(at_once=world.size == 1) as signals:
        ckpt = leader_does(world, lambda: checkpoint_to_resume(cfg, ours, resume, parent_run_id), share=True)
        if isinstance(ckpt, str):  # FINISHED, sent from rank 0
            return Outcome.ALREADY_FINISHED
        if ckpt is not None:
            state.load_state_dict(ckpt, device, world.rank)
        resuming = ckpt is not None
        del ckpt
        leader_does(world, lambda: resumed(ours, state) if resuming else start_run(cfg, ours, init, world))
        run_loop(cfg, state, tracker, device, signals, world)
        if tracker is not None:  # rank 0
            if cfg.video.enabled and learning:
                log_video(cfg, state, tracker, device)
            tracker.finish()
            log.info("%s", finished_line(name, tracker, state))
    return Outcome.FINISHED


FINISHED = "finished"  # what checkpoint_to_resume says of a run another launch finished meanwhile


def look_up(cfg: Config, uri: str, key: str, parent_run_id: str | None, world: World) -> tuple[RunState, bool]:
    """The run's state in the store, and whether it resumes from a checkpoint. A run started on another
    number of ranks is refused before anything of it changes: its checkpoint holds each rank's part."""
    bound_store_requests(uri, cfg.tracking.lease_seconds)  # from this first request on (Tracker.open says why)
    found, run = lookup_run(uri, cfg.tracking.experiment, key)
    if found == RunState.FINISHED:
        log.info("run_key %s already finished; nothing to do", key)
        share_with_sweep(uri, cfg.tracking.experiment, key, parent_run_id)
    size = int(run.data.params.get(WORLD_SIZE_PARAM, 1)) if found == RunState.RESUMABLE else world.size
    if size != world.size:
        raise ConfigError(f"run {run.info.run_id} was trained on {size} ranks and this launch has {world.size}: "
                          f"its checkpoint holds each rank's envs and random streams; resume it on {size} "
                          f"(distributed.procs={size}, or torchrun --nproc-per-node {size})")  # fmt: skip
    # A run that saved a checkpoint resumes from it, which brings its observation statistics; any other
    # (new, or dead before its first checkpoint) starts afresh and measures them.
    return found, found == RunState.RESUMABLE and has_checkpoint(run, Spool(cfg.tracking.spool_dir, run.info.run_id))


def checkpoint_to_resume(cfg: Config, tracker: Tracker, resume: bool, parent_run_id: str | None) -> dict | str | None:
    """The checkpoint the opened run resumes from, None for a fresh start, FINISHED if it is done."""
    log.info("MLflow store %s (run %s, run_key %s)", tracker.uri, tracker.run_id, tracker.run_key)
    log.info("dashboard: %s", dashboard(tracker.uri, tracker.experiment_id))
    if tracker.state == RunState.FINISHED:
        share_with_sweep(tracker.uri, cfg.tracking.experiment, tracker.run_key, parent_run_id)
        return FINISHED
    ckpt = newest_checkpoint(tracker, Spool(cfg.tracking.spool_dir, tracker.run_id))
    if ckpt is None and resume:  # only a launch beside this one could have changed the run since
        raise RunInProgress(f"run {tracker.run_id} changed while this launch opened it; launch again")
    return ckpt


def resumed(tracker: Tracker, state: TrainingState) -> None:
    last = tracker.last_logged_step()  # rows saved with the checkpoint but not yet in MLflow
    tracker.log_rows([row for row in state.curve if row["step"] > last])
    log.info("resumed from update %d (%d agent steps)", state.update, state.curve[-1]["step"] if state.curve else 0)


def start_run(cfg: Config, tracker: Tracker, init: tuple[dict, str] | None, world: World) -> None:
    # The store this run used, wherever it came from (tracking.uri, MLFLOW_TRACKING_URI or the default),
    # and the ranks it is trained on, however they were started.
    ranks = {WORLD_SIZE_PARAM: world.size, ENVS_PER_RANK_PARAM: cfg.scale.num_envs // world.size}
    tracker.log_params(flatten(to_plain(cfg)) | {"tracking.uri": tracker.uri} | ranks)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / CONFIG_ARTIFACT
        path.write_text(redact(OmegaConf.to_yaml(OmegaConf.create(to_plain(cfg)))))
        tracker.log_artifact(path)
    if init is not None:
        tracker.set_tags({"init_from_run": init[1]})
        log.info("initialised from %s (%s)", cfg.init_from, init[1])


def run_loop(
    cfg: Config, state: TrainingState, tracker: Tracker | None, device: torch.device, signals: StopSignals,
    world: World,
) -> None:  # fmt: skip
    """Updates until the budget: collect -> learn -> check -> log -> maybe save.

    Whatever stops the loop early (a signal, divergence, a crash) saves the last completed update
    first, so at most the update in progress is lost. Each rank steps its share of the envs (the
    same envs, with the same seeds, whatever the world size); rank 0 logs and saves.
    """
    batch = cfg.scale.num_envs * cfg.scale.num_steps
    num_updates = math.ceil(cfg.scale.total_steps / batch)
    mine = world.share(cfg.scale.num_envs)
    seeds = env_seeds(cfg.seed, state.update, cfg.scale.num_envs)[mine]
    env_groups = [make_vec_env(cfg.env, [int(s) for s in part], cfg.env_workers)
                  for part in np.array_split(seeds, cfg.env_groups)]  # fmt: skip
    saver = Saver(tracker, state, cfg) if tracker is not None else None
    bar = progress_bar(cfg, state.update * batch, num_updates * batch, world.leader)
    try:
        collector = RolloutCollector(env_groups, cfg.scale.num_steps, device)
        for update in range(state.update + 1, num_updates + 1):
            start = time.perf_counter()
            rollout = collector.collect(state.agent)
            rollout_s = time.perf_counter() - start
            learner = state.learner()  # None for the random agent, which learns nothing
            metrics = {} if learner is None else learn(learner.agent, learner.optimizer, learner.reward_norm, rollout,
                                                         cfg.agent, state.rng, world)  # fmt: skip
            seconds = time.perf_counter() - start
            check_finite(state, metrics, update)
            state.update, state.elapsed_s = update, state.elapsed_s + seconds
            ext_reward = world.mean(rollout.ext_rewards.sum(1)).item()
            episodes = world.gather([{**ep, "env": ep["env"] + mine.start} for ep in rollout.episodes])
            if world.size > 1:
                state.ranks = world.gather(state.rank_part())
            if saver is not None and episodes is not None:  # rank 0, which gathered every rank's episodes
                steps = update * batch
                row = {"update": update, "step": steps, "frames": steps * cfg.env.frame_skip,
                       "time_s": state.elapsed_s, **state.episodes.add([ep for part in episodes for ep in part]),
                       EXT_ROLLOUT_REWARD: ext_reward, **metrics, PERF_SPS: batch / seconds,
                       PERF_ROLLOUT_S: rollout_s, PERF_ENV_S: rollout.env_seconds}  # fmt: skip
                state.curve.append(row)
                saver.completed(final=update == num_updates)
                report(bar, row, batch)
            agree_to_stop(world, signals, saver)
        if saver is not None:
            saver.wait_for_store()
            saver.check_lease()  # the last update's save may have hung past the lease
    except LeaseLost:
        raise  # its state is in the spool; the store's run may be another launch's now
    except BaseException:
        if saver is not None:
            saver.save_last_good()
        raise
    finally:
        bar.close()
        for envs in env_groups:
            envs.close()


def agree_to_stop(world: World, signals: StopSignals, saver: Saver | None) -> None:
    """After each update, every rank stops together: for a signal any rank got, or a lease rank 0 lost."""
    if world.size == 1:
        assert saver is not None
        saver.check_lease()
        signals.check()
        return
    lost = saver is not None and saver.tracker.lease is not None and bool(saver.tracker.lease.lost)
    mine = [isinstance(signals.stop, KeyboardInterrupt), isinstance(signals.stop, Preempted), lost]
    interrupted, preempted, lease_lost = (bool(n) for n in world.sum(torch.tensor(mine, dtype=torch.float64)))
    if lease_lost:
        if saver is not None:
            saver.check_lease()
        raise LeaseLost("rank 0 lost the run's lease")
    if interrupted or preempted:
        signals.check()  # this rank's own signal, else the one another rank got
        raise KeyboardInterrupt() if interrupted else Preempted("SIGTERM (to another rank): preempted; resumable "
                                                                "from its last checkpoint")  # fmt: skip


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
