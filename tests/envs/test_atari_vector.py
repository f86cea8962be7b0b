"""Atari on ale-py's vector env (env.backend=vector) against the Python path, step by step.

The same emulator, seeds and actions give the same game on both (rewards, dones, episode returns and
lengths exactly); the frames differ by preprocessing, within the bound docs/authors-code.md states.
"""

import numpy as np
import pytest

from curiosity.config import ConfigError
from curiosity.envs import VecEnv, env_fn, make_vec_env, validate_env
from curiosity.envs.atari import AtariConfig
from curiosity.envs.atari_vector import AtariVecEnv

# Largest and mean per-pixel difference of a frame (0-255 levels) between the two paths: ale-py takes
# gray before the max over the last two frames and resizes with OpenCV's INTER_AREA, the reference a
# max of RGB frames, float luma and Pillow's bilinear filter, which smooths edges over more pixels.
# Measured over 600 random steps of Breakout, Pong, Seaquest, SpaceInvaders, MsPacman, Freeway and
# Venture: largest 32-53, mean 0.12-3.1 (docs/authors-code.md).
MAX_LEVELS, MEAN_LEVELS = 64, 4.0


def both(game: str, seeds: list[int], **env) -> tuple[VecEnv, AtariVecEnv]:
    python = AtariConfig(game=game, backend="python", **env)
    vector = AtariConfig(game=game, backend="vector", **env)
    return VecEnv(env_fn(python), seeds, 0), AtariVecEnv(vector, seeds, 1)


def play(game: str, steps: int, seeds=(3, 7), **env):
    """Both paths through the same random actions: their observations, rewards, dones and episodes."""
    py, vec = both(game, list(seeds), **env)
    rng = np.random.default_rng(0)
    with py, vec:
        assert (py.num_actions, py.observation_shape) == (vec.num_actions, vec.observation_shape)
        seen = {"py": [py.reset().copy()], "vec": [vec.reset().copy()], "rew": [], "done": [], "ep": []}
        for _ in range(steps):
            actions = rng.integers(py.num_actions, size=len(seeds))
            p, v = py.step(actions), vec.step(actions)
            seen["py"].append(p[0].copy())
            seen["vec"].append(v[0].copy())
            seen["rew"].append((p[1], v[1]))
            seen["done"].append((p[2], v[2]))
            seen["ep"].append((p[3], v[3]))
    return seen


@pytest.mark.slow  # seconds: the inner loop reaches the module through the pinned curves
def test_the_same_game_in_frames_within_the_stated_bound():
    # No no-ops: the only randomness on either path is then the actions, so the two play one game.
    seen = play("Breakout", 400, noop_max=0)
    for p, v in seen["rew"]:
        np.testing.assert_array_equal(p, v)
    for p, v in seen["done"]:
        np.testing.assert_array_equal(p, v)
    assert [p for p, _ in seen["ep"]] == [v for _, v in seen["ep"]]
    assert sum(len(p) for p, _ in seen["ep"]) >= 2  # episodes did end (random Breakout: ~200 steps)
    diff = np.abs(np.stack(seen["py"]).astype(int) - np.stack(seen["vec"]).astype(int))
    assert diff.max() <= MAX_LEVELS and diff.mean() <= MEAN_LEVELS, (diff.max(), diff.mean())
    assert diff.mean() > 0  # the frames do differ: what docs/authors-code.md says is measured here


@pytest.mark.slow
def test_an_episode_end_gives_its_return_and_the_next_episodes_first_frame_repeated():
    # Cut at 20 agent steps: the 21st step ends every episode (the reference's ExtraTimeLimit, max + 1),
    # and returns the reset observation with that step's reward, as VecEnv does.
    seen = play("Pong", 45, noop_max=0, max_episode_steps=20)
    ends = [t for t, (p, v) in enumerate(seen["done"]) if v.any()]
    assert ends == [20, 41] and all(p.all() and v.all() for p, v in (seen["done"][t] for t in ends))
    for t in ends:
        assert [e["length"] for e in seen["ep"][t][1]] == [21, 21]
        assert seen["ep"][t][0] == seen["ep"][t][1]  # the same raw (unclipped) returns
        first = seen["vec"][t + 1]  # the observation after the step that ended the episode
        assert (first == first[:, -1:]).all()  # a new stack: its first frame, four times (not black frames)
        assert first.max() > 0
    assert (seen["vec"][0] == seen["vec"][0][:, -1:]).all()  # so does the very first
    assert not (seen["vec"][2][:, 0] == 0).all()  # and the frames before a stack fills are never black


def test_auto_steps_the_vector_env_except_where_the_room_counter_reads_the_ram():
    breakout = make_vec_env(AtariConfig(game="Breakout"), [0], 0)
    montezuma = make_vec_env(AtariConfig(game="MontezumaRevenge"), [0], 0)
    with breakout, montezuma:
        assert isinstance(breakout, AtariVecEnv) and isinstance(montezuma, VecEnv)
    with make_vec_env(AtariConfig(game="Breakout", backend="python"), [0], 0) as python:
        assert isinstance(python, VecEnv)
    with pytest.raises(ConfigError, match=r"env.backend='cuda'; valid: auto, vector, python"):
        validate_env(AtariConfig(backend="cuda"))
    with pytest.raises(ConfigError, match=r"env.backend='cuda'"):  # and never steps the Python path instead
        make_vec_env(AtariConfig(backend="cuda"), [0], 0)
    with pytest.raises(ConfigError, match=r"cannot count MontezumaRevenge's rooms .* env.backend=auto"):
        validate_env(AtariConfig(game="MontezumaRevenge", backend="vector"))
