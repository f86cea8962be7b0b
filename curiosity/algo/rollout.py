"""Rollout collection: num_envs x num_steps transitions with the current policy (docs/authors-code.md §2.2).

Buffers are env-major, (num_envs, num_steps, ...), because minibatches are whole env segments.
The final observation of a segment is kept (x_T) and becomes the first observation of the next
rollout, so no transition is collected twice.

Observations are stacks of K frames in which consecutive stacks share K-1 frames, so only each
observation's newest frame is stored (uint8), once: x_t's K frames are rebuilt on demand from
`frames` and the episode starts (a reset stack repeats its first frame). At 2048 envs x 128 steps
that is 1.9 GB instead of 7.4 GB.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import torch

from curiosity.envs import VecEnv


@dataclass
class Segments:
    """Whole env segments of a rollout: what the reward pass and the PPO losses consume.

    Whole, because the feature and dynamics losses need x_{t+1} of every x_t. Per-step tensors are
    flattened env-major, (m * T, ...); `stacks` is followed by each segment's last observation.
    """

    num_envs: int  # m
    num_steps: int  # T
    stacks: torch.Tensor  # (m * T + m, K, H, W) uint8: [x_{e,t} for e, t < T], then [x_{e,T} for e]
    actions: torch.Tensor  # (m * T,) a_t
    logp: torch.Tensor  # (m * T,) log pi(a_t | x_t) at collection time
    advantages: torch.Tensor | None = None  # (m * T,), for the PPO losses
    returns: torch.Tensor | None = None  # (m * T,)
    features: tuple[torch.Tensor, torch.Tensor] | None = None  # cached (phi_t, phi_{t+1}), (m * T, ...) each


@dataclass
class Rollout:
    frames: torch.Tensor  # (E, T + K, H, W) uint8: x_0's K frames, then the newest frame of x_1 .. x_T
    starts: torch.Tensor  # (E, T + 1) int64: index in frames of x_t's episode's first frame, -1 if before x_0
    actions: torch.Tensor  # (E, T) int64: a_t (the joint action, whatever the heads: curiosity/algo/actions.py)
    logp: torch.Tensor  # (E, T) log pi(a_t | x_t) at collection time
    values: torch.Tensor  # (E, T) V(x_t)
    last_values: torch.Tensor  # (E,) V(x_T)
    ext_rewards: torch.Tensor  # (E, T) raw game reward for a_t
    dones: torch.Tensor  # (E, T) the episode ended with a_t (x_{t+1} is a reset observation)
    episodes: list[dict] = field(default_factory=list)  # episodes that finished during this rollout
    env_seconds: float = 0.0  # time spent waiting for the envs

    @property
    def num_envs(self) -> int:
        return self.actions.shape[0]

    @property
    def num_steps(self) -> int:
        return self.actions.shape[1]

    @property
    def stack(self) -> int:
        return self.frames.shape[1] - self.num_steps

    def stacks(self, envs: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        """x_0 .. x_T of the chosen envs, as uint8 (m, T + 1, K, H, W) frame stacks.

        Slot k of x_t is frames[t + k] (the newest, k = K-1, is frames[t + K - 1]), except that no
        slot reaches back past the first frame of x_t's episode: a fresh episode repeats it.
        """
        return self.frames.flatten(0, 1)[self._frame_index(envs)]

    def segment_stacks(self, envs: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        """The same stacks as (m * T + m, K, H, W): [x_{e,t} for e, t < T], then [x_{e,T} for e].

        The layout of the update's network passes (see agent.split_next), gathered in one pass
        rather than gathered and then concatenated.
        """
        index = self._frame_index(envs)
        return self.frames.flatten(0, 1)[torch.cat([index[:, :-1].flatten(0, 1), index[:, -1]])]

    def minibatches(
        self,
        envs_per_batch: int,
        order: torch.Tensor | None = None,
        advantages: torch.Tensor | None = None,
        returns: torch.Tensor | None = None,
        features: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> Iterator[Segments]:
        """The rollout as Segments of `envs_per_batch` envs (the last may hold fewer): in env order (the
        reward pass's chunks), or in `order` (a permutation: the PPO epochs' minibatches). The (E, T, ...)
        advantages, returns and cached features are cut along with them."""
        e = self.num_envs
        for lo in range(0, e, envs_per_batch):
            envs = slice(lo, min(e, lo + envs_per_batch)) if order is None else order[lo : lo + envs_per_batch]
            yield Segments(
                num_envs=len(range(e)[envs]) if isinstance(envs, slice) else len(envs),
                num_steps=self.num_steps,
                stacks=self.segment_stacks(envs),
                actions=self.actions[envs].flatten(),
                logp=self.logp[envs].flatten(),
                advantages=None if advantages is None else advantages[envs].flatten(),
                returns=None if returns is None else returns[envs].flatten(),
                features=None
                if features is None
                else (features[0][envs].flatten(0, 1), features[1][envs].flatten(0, 1)),
            )

    def _frame_index(self, envs: torch.Tensor | slice) -> torch.Tensor:
        """(m, T + 1, K) row of each stack slot in frames.flatten(0, 1)."""
        dev = self.frames.device
        env_ids = torch.arange(self.num_envs, device=dev)[envs]
        t = torch.arange(self.num_steps + 1, device=dev)
        k = torch.arange(self.stack, device=dev)
        index = torch.maximum(t[None, :, None] + k[None, None, :], self.starts[envs][:, :, None])
        return env_ids[:, None, None] * self.frames.shape[1] + index


class RolloutCollector:
    """Steps the envs with the current policy. The envs may come in groups (the reference's nlumps):
    while one group steps in its worker processes, the policy runs on the next group's observations,
    which hides inference (on a GPU: the transfer too) behind emulation. Lumps change when data is
    collected, never what."""

    def __init__(self, envs: VecEnv | list[VecEnv], num_steps: int, device: torch.device):
        self.groups = list(envs) if isinstance(envs, (list, tuple)) else [envs]
        bounds = [0]
        for group in self.groups:
            bounds.append(bounds[-1] + group.num_envs)
        self.slices = [slice(lo, hi) for lo, hi in itertools.pairwise(bounds)]
        self.num_envs = bounds[-1]
        self.observation_shape = self.groups[0].observation_shape
        self.num_steps = num_steps
        self.device = device
        self.next_obs = torch.cat([torch.from_numpy(group.reset().copy()) for group in self.groups]).to(device)

    @torch.no_grad()
    def collect(self, agent) -> Rollout:
        e, t_max, dev = self.num_envs, self.num_steps, self.device
        k, h, w = self.observation_shape
        frames = torch.empty((e, t_max + k, h, w), dtype=torch.uint8, device=dev)
        starts = torch.full((e, t_max + 1), -1, dtype=torch.int64, device=dev)
        actions = torch.empty((e, t_max), dtype=torch.int64, device=dev)
        logp = torch.empty((e, t_max), device=dev)
        values = torch.empty((e, t_max), device=dev)
        rewards = torch.empty((e, t_max), device=dev)
        dones = torch.empty((e, t_max), dtype=torch.bool, device=dev)
        episodes: list[dict] = []
        env_seconds = 0.0
        frames[:, :k] = self.next_obs

        def act(i: int, t: int) -> None:
            envs = self.slices[i]
            with agent.autocast():
                logits, value = agent.policy(agent.normalise(self.next_obs[envs]))
            logits = logits.float()
            action = agent.heads.sample(logits)
            self.groups[i].step_async(action.cpu().numpy())
            actions[envs, t] = action
            logp[envs, t] = agent.heads.log_prob(logits, action)
            values[envs, t] = value.float()

        def receive(i: int, t: int) -> None:
            nonlocal env_seconds
            envs = self.slices[i]
            start = time.perf_counter()
            next_obs, reward, done, finished = self.groups[i].step_wait()
            env_seconds += time.perf_counter() - start
            self.next_obs[envs] = torch.from_numpy(next_obs).to(dev)
            frames[envs, t + k] = self.next_obs[envs, -1]
            done_t = torch.from_numpy(done).to(dev)
            # x_{t+1} after a done is a reset stack: its episode begins at its own newest frame.
            starts[envs, t + 1] = torch.where(done_t, t + k, starts[envs, t])
            rewards[envs, t] = torch.from_numpy(reward).to(dev)
            dones[envs, t] = done_t
            episodes.extend({**ep, "env": ep["env"] + envs.start} for ep in finished)

        for t in range(t_max):
            for i in range(len(self.groups)):
                if t > 0:
                    receive(i, t - 1)
                act(i, t)
        for i in range(len(self.groups)):
            receive(i, t_max - 1)
        with agent.autocast():
            _, last_values = agent.policy(agent.normalise(self.next_obs))
        last_values = last_values.float()
        return Rollout(frames, starts, actions, logp, values, last_values, rewards, dones, episodes, env_seconds)
