"""Rollout storage: each frame is stored once, and every observation stack is rebuilt exactly."""

import functools

import numpy as np
import torch

from curiosity.algo.agent import RandomAgent
from curiosity.algo.rollout import RolloutCollector
from curiosity.envs import make_vec_env
from curiosity.envs.atari import AtariConfig
from curiosity.envs.vector import VecEnv
from curiosity.envs.wrappers import FrameStack, ProcessFrame84
from curiosity.study.validation import rollout_bytes
from tests.fake_env import CountingEnv


class Recording:
    """A VecEnv that remembers every observation it hands out (what the policy saw)."""

    def __init__(self, venv):
        self.venv, self.seen = venv, []
        self.num_envs, self.observation_shape = venv.num_envs, venv.observation_shape

    def reset(self):
        obs = self.venv.reset()
        self.seen.append(obs.copy())
        return obs

    def step_async(self, actions):
        self.venv.step_async(actions)

    def step_wait(self):
        obs, *rest = self.venv.step_wait()
        self.seen.append(obs.copy())
        return (obs, *rest)


def stacked_counting_env(lengths=(2, 9)):
    return FrameStack(ProcessFrame84(CountingEnv(episode_frames=lengths, shape=(84, 84, 3))))


def collect_twice(venv, steps):
    rec = Recording(venv)
    collector = RolloutCollector(rec, steps, torch.device("cpu"))
    torch.manual_seed(0)
    first = collector.collect(RandomAgent(venv.num_actions))
    second = collector.collect(RandomAgent(venv.num_actions))
    return rec.seen, first, second


def test_stacks_are_rebuilt_exactly_across_resets():
    venv = VecEnv(functools.partial(stacked_counting_env), seeds=list(range(6)), num_workers=0)
    seen, first, second = collect_twice(venv, steps=20)
    assert first.dones.any(dim=1).all()  # every env reset inside the segment, at different steps
    assert len({tuple(d.nonzero().flatten().tolist()) for d in first.dones}) > 1
    expected = np.stack(seen[:21], axis=1)  # x_0 .. x_20 as the envs produced them
    np.testing.assert_array_equal(first.stacks().numpy(), expected)
    # The next rollout starts from this one's last observation.
    np.testing.assert_array_equal(second.stacks().numpy(), np.stack(seen[20:41], axis=1))
    idx = torch.tensor([4, 1])
    np.testing.assert_array_equal(first.stacks(idx).numpy(), expected[[4, 1]])
    # The update's layout: every x_t (t < T) of the chosen envs in env-major order, then their x_T.
    segment = np.concatenate([expected[[4, 1], :-1].reshape(-1, *expected.shape[2:]), expected[[4, 1], -1]])
    np.testing.assert_array_equal(first.segment_stacks(idx).numpy(), segment)
    np.testing.assert_array_equal(first.segment_stacks(slice(1, 3)).numpy()[-2:], expected[1:3, -1])
    venv.close()


def test_atari_stacks_are_rebuilt_exactly():
    with make_vec_env(AtariConfig(game="Pong", max_episode_steps=7), seeds=[0, 1, 2], num_workers=0) as venv:
        seen, first, _ = collect_twice(venv, steps=16)
    assert first.dones.sum() >= 3
    np.testing.assert_array_equal(first.stacks().numpy(), np.stack(seen[:17], axis=1))


def test_each_frame_is_stored_once():
    venv = VecEnv(functools.partial(stacked_counting_env), seeds=[0, 1], num_workers=0)
    _, first, _ = collect_twice(venv, steps=12)
    assert first.frames.shape == (2, 12 + 4, 84, 84) and first.frames.dtype == torch.uint8
    buffers = [first.frames, first.starts, first.actions, first.logp, first.values, first.last_values,
               first.ext_rewards, first.dones]  # fmt: skip
    # The memory check in config validation counts exactly these buffers.
    assert sum(b.numel() * b.element_size() for b in buffers) == rollout_bytes(2, 12, (4, 84, 84))
    venv.close()


def test_2048_envs_storage_is_within_1_2x_of_the_unique_frames():
    frames = 2048 * 128 * 84 * 84
    ratio = rollout_bytes(2048, 128, (4, 84, 84)) / frames
    assert ratio <= 1.2, ratio


def test_lumps_collect_the_same_stacks_in_env_order():
    make = functools.partial(stacked_counting_env)
    groups = [
        Recording(VecEnv(make, seeds=[0, 1, 2], num_workers=0)),
        Recording(VecEnv(make, seeds=[3, 4], num_workers=0)),
    ]
    collector = RolloutCollector(groups, 20, torch.device("cpu"))
    torch.manual_seed(0)
    rollout = collector.collect(RandomAgent(3))
    expected = np.concatenate([np.stack(group.seen[:21], axis=1) for group in groups])
    np.testing.assert_array_equal(rollout.stacks().numpy(), expected)
    assert {ep["env"] for ep in rollout.episodes} == {0, 1, 2, 3, 4}  # the second group's envs are 3 and 4
    for group in groups:
        group.venv.close()
