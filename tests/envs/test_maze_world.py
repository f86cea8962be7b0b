"""curiosity/envs/maze_world.py: the 9-room layout, the terminal reward, the actions and the noisy TV."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from curiosity.envs import env_fn
from curiosity.envs.maze import MazeConfig
from curiosity.envs.maze_world import (  # miniworld and pyglet as this module sets them up: headless
    CHANNELS,
    FORWARD,
    LEFT,
    NOOP,
    RIGHT,
    TV,
    NineRoomMaze,
    miniworld,
    pyglet,
    rgba_bytes,
)


@pytest.fixture(scope="module")
def maze():
    env = NineRoomMaze(tv=True)
    yield env
    env.close()


def face(env, target):
    """Turn the agent (exactly, as a test fixture) towards a point of the floor."""
    dx, dz = target[0] - env.agent.pos[0], target[2] - env.agent.pos[2]
    env.agent.dir = math.atan2(-dz, dx)  # MiniWorld: dir 0 looks along +x, positive turns to -z


def walk_to(env, target, max_steps=400):
    """Step FORWARD towards `target`, re-aiming each step; returns the rewards seen."""
    rewards = []
    for _ in range(max_steps):
        face(env, target)
        _, reward, terminated, truncated, info = env.step(FORWARD)
        rewards.append(reward)
        if terminated or truncated or np.hypot(*(env.agent.pos - target)[[0, 2]]) < 0.2:
            break
    return rewards, terminated, info


def centre(env, number):
    min_x, max_x, min_z, max_z = env.room_bounds(number)
    return np.array([(min_x + max_x) / 2, 0.0, (min_z + max_z) / 2])


def test_nine_rooms_in_a_3x3_grid_with_start_in_room_1_and_the_goal_in_room_9(maze):
    assert len(maze.maze_rooms) == 9
    for number in range(1, 10):
        row, col = divmod(number - 1, 3)
        assert maze.room_of(centre(maze, number)) == number
        assert centre(maze, number)[0] == pytest.approx(col * 7 + 3) and centre(maze, number)[2] == pytest.approx(
            row * 7 + 3
        )
    assert maze.room_of(maze.goal.pos) == 9
    for seed in range(20):
        _, info = maze.reset(seed=seed)
        assert info == {"room": 1, "tv_presses": 0} and maze.room_of(maze.agent.pos) == 1
    # room 9 is the furthest room from room 1: 4 doorways on any path
    assert max(range(1, 10), key=lambda n: abs((n - 1) // 3) + abs((n - 1) % 3)) == 9


@pytest.mark.parametrize(
    "a,b", [(1, 2), (2, 3), (4, 5), (5, 6), (7, 8), (8, 9), (1, 4), (4, 7), (2, 5), (5, 8), (3, 6), (6, 9)]
)
def test_every_doorway_can_be_walked_through(maze, a, b):
    maze.reset(seed=0)
    maze.agent.pos = centre(maze, a)
    walk_to(maze, centre(maze, b))
    assert maze.room_of(maze.agent.pos) == b and maze.room == b


def test_walls_without_a_doorway_stop_the_agent(maze):
    maze.reset(seed=0)
    maze.agent.pos = centre(maze, 1)
    walk_to(maze, centre(maze, 5), max_steps=200)  # diagonal: into the corner, never through it
    assert maze.room_of(maze.agent.pos) == 1


def test_the_reward_is_1_only_at_the_goal_and_the_episode_ends_there(maze):
    maze.reset(seed=1)
    rewards = []
    for room in (1, 2, 3, 6, 9):  # a shortest route, room by room
        got, terminated, info = walk_to(maze, centre(maze, room) if room != 9 else maze.goal.pos)
        rewards += got
    assert terminated and rewards[-1] == 1.0 and set(rewards[:-1]) == {0.0}
    assert info["room"] == 9 and len(rewards) > 26 / 0.15  # at least 26 m at 0.15 m a step


def test_a_random_agent_is_not_rewarded_and_the_time_limit_truncates():
    env = NineRoomMaze(max_episode_steps=300)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for step in range(1, 301):
        _, reward, terminated, truncated, _ = env.step(int(rng.integers(4)))
        assert reward == 0.0 and not terminated
        assert truncated == (step == 300)
    env.close()


def test_actions_turn_15_degrees_and_step_015_m(maze):
    maze.reset(seed=2)
    pos, heading = maze.agent.pos.copy(), maze.agent.dir
    maze.step(LEFT)
    assert maze.agent.dir - heading == pytest.approx(math.radians(15))
    maze.step(RIGHT)
    maze.step(RIGHT)
    assert maze.agent.dir - heading == pytest.approx(math.radians(-15))
    np.testing.assert_array_equal(maze.agent.pos, pos)
    maze.step(NOOP)
    assert maze.agent.dir - heading == pytest.approx(math.radians(-15))
    np.testing.assert_array_equal(maze.agent.pos, pos)
    maze.agent.pos, maze.agent.dir = centre(maze, 1), 0.0  # facing east, 3 m from the wall
    maze.step(FORWARD)
    assert np.linalg.norm(maze.agent.pos - centre(maze, 1)) == pytest.approx(0.15)


def test_the_tv_action_changes_the_picture_and_nothing_else(maze):
    maze.reset(seed=3)
    maze.agent.pos = centre(maze, 1)
    face(maze, maze.screen.pos)
    obs, *_ = maze.step(NOOP)
    pictures, changed = {maze.screen.tex.name}, 0
    for presses in range(1, 11):
        pos, heading, picture = maze.agent.pos.copy(), maze.agent.dir, maze.screen.tex.name
        new, reward, terminated, truncated, info = maze.step(TV)
        np.testing.assert_array_equal(maze.agent.pos, pos)
        assert maze.agent.dir == heading and reward == 0.0 and not terminated and info["tv_presses"] == presses
        pictures.add(maze.screen.tex.name)
        if maze.screen.tex.name != picture:
            changed += 1
            assert np.abs(new.astype(int) - obs).sum() > 0  # the agent sees the new picture
        obs = new
    assert changed >= 8 and len(pictures) >= 8 and pictures <= set(CHANNELS) and len(CHANNELS) == 82
    # Looking away, a press changes nothing the agent can see.
    face(maze, centre(maze, 2))
    before, *_ = maze.step(NOOP)
    after, *_ = maze.step(TV)
    np.testing.assert_array_equal(before, after)


def test_without_the_tv_there_are_4_actions_and_no_screen():
    env = NineRoomMaze()
    assert env.action_space.n == 4 and env.screen is None
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step(TV)
    env.close()


def test_seeded_episodes_are_identical():
    runs = []
    for _ in range(2):
        env = env_fn(MazeConfig(tv=True))()
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(7)
        frames = [obs]
        for _ in range(60):
            frames.append(env.step(int(rng.integers(5)))[0])
        env.close()
        runs.append(np.stack(frames))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = env_fn(MazeConfig(tv=True))()
    assert not np.array_equal(other.reset(seed=8)[0], runs[0][0])  # another seed, another start
    other.close()


def test_textures_get_the_rgba_pixels_pyglets_own_conversion_gives(maze):  # the maze: a GL context
    textures = Path(miniworld.__file__).parent / "textures"
    portraits = (pyglet.image.load(str(textures / "portraits" / f"{c}.png")).get_image_data() for c in CHANNELS)
    padded = next(p for p in portraits if abs(p.pitch) != p.width * len(p.format))  # rows padded to 4 bytes
    for image in (pyglet.image.load(str(textures / "cardboard_4.png")).get_image_data(), padded):
        assert rgba_bytes(image) == image.get_data("RGBA", image.width * 4)  # pyglet's per-pixel swizzle
