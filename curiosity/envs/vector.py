"""N Gymnasium envs stepped as one batch, in worker processes or in-process.

Semantics follow the reference's ShmemVecEnv (docs/authors-code.md §2.2):
- same-step autoreset: when an episode ends, the env is reset inside that step and the reset
  observation is returned with done=True and that step's reward, so every stored transition is the
  result of a real action (Gymnasium's default NEXT_STEP mode would insert a fake one);
- Monitor-style statistics: each finished episode reports its raw (unclipped) return and length in
  agent steps, plus whatever the env put in `info["episode_extra"]`.
Observations go through shared memory; only actions, rewards, dones and episode records are pickled.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import signal
import traceback
from collections.abc import Callable
from multiprocessing.shared_memory import SharedMemory

import numpy as np


def action_heads(env) -> tuple[int, ...]:
    """The sizes of an env's action heads (curiosity/algo/actions.py): a family with several declares
    `action_heads` on a wrapper and encodes the joint action in its Discrete space; else one head."""
    try:
        return tuple(env.get_wrapper_attr("action_heads"))
    except AttributeError:
        return (int(env.action_space.n),)


class EnvGroup:
    """A slice of the batch: steps its envs one after the other and writes observations into `obs_out`."""

    def __init__(self, envs: list, seeds: list[int], obs_out: np.ndarray, first_index: int = 0):
        self.envs = envs
        self.seeds = seeds
        self.obs_out = obs_out
        self.first_index = first_index
        self.ep_return = np.zeros(len(envs), np.float64)
        self.ep_length = np.zeros(len(envs), np.int64)

    def reset(self) -> None:
        for i, env in enumerate(self.envs):
            self.obs_out[i], _ = env.reset(seed=self.seeds[i])
        self.ep_return[:] = 0
        self.ep_length[:] = 0

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[dict]]:
        rewards = np.zeros(len(self.envs), np.float32)
        dones = np.zeros(len(self.envs), bool)
        episodes = []
        for i, env in enumerate(self.envs):
            obs, reward, terminated, truncated, info = env.step(int(actions[i]))
            self.ep_return[i] += reward
            self.ep_length[i] += 1
            if terminated or truncated:
                episodes.append(
                    {
                        "env": self.first_index + i,
                        "return": float(self.ep_return[i]),
                        "length": int(self.ep_length[i]),
                        **info.get("episode_extra", {}),
                    }
                )
                self.ep_return[i] = 0
                self.ep_length[i] = 0
                obs, _ = env.reset()
            self.obs_out[i] = obs
            rewards[i] = reward
            dones[i] = terminated or truncated
        return rewards, dones, episodes

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(conn, env_fn, seeds, shm_name, shape, lo, hi) -> None:
    # The main process handles Ctrl-C and preemption (a scheduler signals the whole process group):
    # it checkpoints, then closes us. If it dies outright, recv() raises EOFError and we exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    shm = SharedMemory(name=shm_name)
    try:
        obs = np.ndarray(shape, np.uint8, buffer=shm.buf)[lo:hi]
        group = EnvGroup([env_fn() for _ in seeds], seeds, obs, lo)
        conn.send(("ok", None))
        while True:
            cmd, data = conn.recv()
            if cmd == "step":
                conn.send(("ok", group.step(data)))
            elif cmd == "reset":
                group.reset()
                conn.send(("ok", None))
            else:
                group.close()
                break
    except EOFError:  # the main process died
        pass
    except Exception:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
    finally:
        del obs
        shm.close()


class VecEnv:
    """Batch of `len(seeds)` envs built by `env_fn`; env i is seeded with seeds[i] on its first reset."""

    def __init__(self, env_fn: Callable, seeds: list[int], num_workers: int):
        probe = env_fn()
        self.observation_shape = probe.observation_space.shape
        self.num_actions = int(probe.action_space.n)  # joint actions
        self.action_heads = action_heads(probe)
        probe.close()
        self.num_envs = len(seeds)
        shape = (self.num_envs, *self.observation_shape)
        self._shm: SharedMemory | None = SharedMemory(create=True, size=int(np.prod(shape)))
        self.obs = np.ndarray(shape, np.uint8, buffer=self._shm.buf)
        self._procs: list = []
        self._conns: list = []
        self._group = None
        if num_workers == 0:
            self._group = EnvGroup([env_fn() for _ in seeds], seeds, self.obs)
            return
        if mp.get_start_method(allow_none=True) not in mp.get_all_start_methods():
            # Inside a joblib (loky) worker the global start method is 'loky', which spawned children
            # inherit and cannot resolve; nothing else in this process starts processes.
            mp.set_start_method("spawn", force=True)
        ctx = mp.get_context("spawn")  # never fork a process that holds torch threads
        bounds = np.linspace(0, self.num_envs, min(num_workers, self.num_envs) + 1).astype(int)
        self._slices = list(itertools.pairwise(bounds))
        for lo, hi in self._slices:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker, args=(child, env_fn, seeds[lo:hi], self._shm.name, shape, lo, hi), daemon=True
            )
            proc.start()
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)
        try:
            for conn in self._conns:
                self._receive(conn)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _receive(conn):
        try:
            status, payload = conn.recv()
        except EOFError:
            raise RuntimeError("an env worker process died") from None
        if status == "error":
            raise RuntimeError(f"an env worker failed:\n{payload}")
        return payload

    def reset(self) -> np.ndarray:
        """Reset every env; returns the shared observation buffer (overwritten by the next step)."""
        if self._group is not None:
            self._group.reset()
        else:
            for conn in self._conns:
                conn.send(("reset", None))
            for conn in self._conns:
                self._receive(conn)
        return self.obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._group is not None:
            self._pending = self._group.step(actions)
            return
        for conn, (lo, hi) in zip(self._conns, self._slices, strict=True):
            conn.send(("step", actions[lo:hi]))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Returns (observations, rewards, dones, finished episodes); observations as in reset()."""
        if self._group is not None:
            rewards, dones, episodes = self._pending
            return self.obs, rewards, dones, episodes
        results = [self._receive(conn) for conn in self._conns]
        rewards = np.concatenate([r[0] for r in results])
        dones = np.concatenate([r[1] for r in results])
        episodes = [e for r in results for e in r[2]]
        return self.obs, rewards, dones, episodes

    def step(self, actions: np.ndarray):
        self.step_async(actions)
        return self.step_wait()

    def close(self) -> None:
        if self._group is not None:
            self._group.close()
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except OSError:
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()  # it ignores SIGTERM
        self._procs, self._conns, self._group = [], [], None
        if self._shm is not None:
            del self.obs
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
