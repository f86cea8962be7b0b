"""curiosity/envs/wrappers.py: the preprocessing wrappers' semantics (docs/authors-code.md §5.1)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from curiosity.envs.wrappers import ExtraTimeLimit, FrameSkip, FrameStack, MaxAndSkip, ProcessFrame84, process_frame84
from tests.fake_env import CountingEnv


class PatternEnv(CountingEnv):
    """Frame t is filled with pattern(t)."""

    def __init__(self, pattern, **kw):
        super().__init__(**kw)
        self.pattern = pattern

    def _frame(self):
        return np.full(self.shape, self.pattern(self.t), np.uint8)


def test_max_and_skip_sums_rewards_and_maxes_the_last_two_frames():
    env = MaxAndSkip(PatternEnv(lambda t: 200 if t == 3 else t), skip=4)
    env.reset()
    obs, reward, *_ = env.step(1)
    assert reward == 1 + 2 + 3 + 4
    assert obs.max() == 200  # max of frames 3 and 4, although frame 4 is 4
    obs, reward, *_ = env.step(1)
    assert reward == 5 + 6 + 7 + 8 and obs.max() == 8
    assert env.unwrapped.actions == [1] * 8


def test_max_and_skip_stops_at_episode_end_and_keeps_previous_frame():
    env = MaxAndSkip(PatternEnv(lambda t: 0 if t == 5 else 100 + t, episode_frames=5), skip=4)
    env.reset()
    env.step(0)  # frames 1..4
    obs, reward, terminated, *_ = env.step(0)  # frame 5 ends it
    assert terminated and reward == 5
    assert obs.max() == 104  # the two-frame buffer spans steps: max(frame 4, frame 5)


def test_frame_skip_keeps_the_last_frame():
    env = FrameSkip(PatternEnv(lambda t: 200 if t == 3 else t), skip=4)
    env.reset()
    obs, reward, *_ = env.step(0)
    assert obs.max() == 4 and reward == 10


def test_process_frame84_matches_the_reference_formula():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (210, 160, 3), dtype=np.uint8)
    out = process_frame84(frame)
    f = frame.astype(np.float32)
    gray = f[..., 0] * 0.299 + f[..., 1] * 0.587 + f[..., 2] * 0.114
    expected = np.array(Image.fromarray(gray).resize((84, 84), resample=Image.BILINEAR), dtype=np.uint8)
    assert out.dtype == np.uint8 and out.shape == (84, 84)
    np.testing.assert_array_equal(out, expected)
    assert process_frame84(frame, crop=True).shape == (84, 84)


def test_frame_stack_oldest_first_and_repeats_reset_frame():
    env = FrameStack(ProcessFrame84(CountingEnv()))
    obs, _ = env.reset()
    assert obs.shape == (4, 84, 84) and (obs == 0).all()
    for _ in range(5):
        obs, *_ = env.step(0)
    assert [int(obs[i, 0, 0]) for i in range(4)] == [2, 3, 4, 5]


def test_extra_time_limit_allows_max_plus_one_steps():
    env = ExtraTimeLimit(CountingEnv(episode_frames=10**6), max_episode_steps=4500)
    env.reset()
    for step in range(1, 4502):
        _, _, terminated, truncated, _ = env.step(0)
        assert truncated == (step == 4501) and not terminated
    env.reset()
    assert not env.step(0)[3]  # the counter restarts with the episode
