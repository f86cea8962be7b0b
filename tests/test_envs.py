"""Wrapper and vector-env semantics (docs/authors-code.md §2.2, §5.1): same-step reset, raw returns, caps, max-pool."""

import functools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from curiosity.config import ConfigError
from curiosity.envs import env_fn, make_vec_env, validate_env
from curiosity.envs.atari import AtariConfig, NoopReset, games
from curiosity.envs.vector import VecEnv
from curiosity.envs.wrappers import ExtraTimeLimit, FrameSkip, FrameStack, MaxAndSkip, ProcessFrame84, process_frame84
from tests.fake_env import BrokenEnv, CountingEnv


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


def test_noop_reset_plays_between_one_and_noop_max_noops():
    counts = set()
    for seed in range(40):
        env = NoopReset(CountingEnv(), noop_max=30)
        env.reset(seed=seed)
        counts.add(len(env.unwrapped.actions))
        assert set(env.unwrapped.actions) <= {0}
    assert min(counts) >= 1 and max(counts) <= 30 and len(counts) > 5


@pytest.mark.parametrize("workers", [0, 2])
def test_vec_env_same_step_autoreset_and_raw_returns(workers):
    # Each env: reward t at frame t, episode of 3 frames -> return 1+2+3 = 6 (unclipped).
    make = functools.partial(CountingEnv, episode_frames=3)  # picklable: workers are spawned
    with VecEnv(make, seeds=[1, 2, 3], num_workers=workers) as venv:
        obs = venv.reset()
        assert obs.shape == (3, 210, 160, 3) and (obs == 0).all()
        for step in range(1, 7):
            obs, rewards, dones, episodes = venv.step(np.array([1, 2, 0]))
            expected_t = step % 3  # after the 3rd step the env is reset in the same step
            assert (obs == expected_t).all()
            assert rewards.tolist() == [float((step - 1) % 3 + 1)] * 3
            assert dones.tolist() == [step % 3 == 0] * 3
            if step % 3 == 0:
                assert sorted(ep["env"] for ep in episodes) == [0, 1, 2]
                assert all(ep["return"] == 6.0 and ep["length"] == 3 for ep in episodes)
            else:
                assert episodes == []


def test_vec_env_never_steps_an_env_without_an_action():
    venv = VecEnv(lambda: CountingEnv(episode_frames=2), seeds=[0], num_workers=0)
    venv.reset()
    for _ in range(5):
        venv.step(np.array([2]))
    env = venv._group.envs[0]
    assert env.actions == [2] * 5  # every transition is a real action: no NEXT_STEP no-op reset steps
    assert env.resets == 3  # the first reset plus one per finished episode
    venv.close()


def test_vec_env_reports_worker_errors():
    with VecEnv(BrokenEnv, seeds=[0, 1], num_workers=2) as venv:
        venv.reset()
        with pytest.raises(RuntimeError, match="boom"):
            venv.step(np.array([0, 0]))


def test_env_workers_stay_light():
    """Spawn runs the parent's main module again in every env worker, as `__mp_main__`; for run.py
    that must not load the trainer's heavy libraries (129 MB more per 64-env worker when it did)."""
    heavy = ("torch", "mlflow", "pandas", "pyarrow")
    probe = (
        "import runpy, sys; runpy.run_path('run.py', run_name='__mp_main__'); "
        f"print([m for m in {heavy!r} if m in sys.modules])"
    )
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", probe], cwd=root, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_atari_env_observation_and_action_space():
    env = env_fn(AtariConfig(game="Breakout"))()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert env.action_space.n == 4  # minimal action set
    assert env.unwrapped._frameskip == 1  # the wrappers skip frames, not ALE
    assert env.unwrapped.ale.getFloat("repeat_action_probability") == 0.0  # no sticky actions


def test_atari_episode_cap_and_montezuma_rooms():
    cfg = AtariConfig(game="MontezumaRevenge", max_episode_steps=30)
    with make_vec_env(cfg, seeds=[0, 1], num_workers=0) as venv:
        venv.reset()
        episodes = []
        for _ in range(31):
            *_, finished = venv.step(np.zeros(2, np.int64))
            episodes += finished
    assert len(episodes) == 2
    assert all(ep["length"] == 31 for ep in episodes)  # truncated after max_episode_steps + 1
    assert all(ep["visited_rooms"] == [1] for ep in episodes)  # standing still in the first room


def test_atari_returns_are_unclipped():
    # Space Invaders pays 5 to 30 points an alien: step rewards above 1 reach the agent as they are
    # (clipping happens only in the training reward), and each episode's return is their raw sum.
    cfg = AtariConfig(game="SpaceInvaders", max_episode_steps=200)
    with make_vec_env(cfg, seeds=list(range(4)), num_workers=0) as venv:
        venv.reset()
        rng = np.random.default_rng(0)
        running = np.zeros(4)
        checked, largest = 0, 0.0
        for _ in range(402):
            _, rewards, dones, finished = venv.step(rng.integers(0, venv.num_actions, 4))
            running += rewards
            largest = max(largest, float(rewards.max()))
            for ep in finished:
                assert ep["return"] == running[ep["env"]]
                checked += 1
            running[dones] = 0
    assert checked >= 4 and largest > 1


def test_every_game_name_is_validated():
    assert {"Breakout", "MontezumaRevenge", "Pong", "Seaquest"} <= set(games())
    validate_env(AtariConfig(game="Pong"))
    with pytest.raises(ConfigError, match="Did you mean Breakout") as err:
        validate_env(AtariConfig(game="Breakot"))
    assert "Valid games:" in str(err.value) and "MontezumaRevenge" in str(err.value)
