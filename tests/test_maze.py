"""The 3-D maze, its noisy TV, and any Gymnasium env by id: layout, reward, actions, rendering, runs."""

import math
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from mlflow import MlflowClient

from analysis import figures
from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from curiosity.config import ConfigError
from curiosity.envs import env_fn, validate_env
from curiosity.envs.gym_env import GymConfig
from curiosity.envs.maze import MazeConfig
from curiosity.envs.maze_world import CHANNELS, FORWARD, LEFT, NOOP, RIGHT, TV, NineRoomMaze
from curiosity.run.episodes import EpisodeStats
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli, run_sweep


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


# -- the world ----------------------------------------------------------------------------------------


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


def test_the_family_observes_84x84_gray_stacks_and_reports_episode_metrics():
    env = env_fn(MazeConfig(tv=True, max_episode_steps=5))()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and obs.std() > 5  # a picture, not a blank
    for _ in range(4):
        _, _, _, truncated, info = env.step(TV)
    assert not truncated
    _, _, terminated, truncated, info = env.step(FORWARD)
    assert truncated and not terminated
    assert info["episode_extra"] == {"success": 0.0, "rooms_per_episode": 1, "visited_rooms": [1], "tv_presses": 4}
    env.close()


def test_numeric_episode_extras_are_averaged_and_lists_are_pooled():
    stats = EpisodeStats()
    stats.add([{"return": 1.0, "length": 9, "success": 1.0, "visited_rooms": [1, 2]}])
    metrics = stats.add([{"return": 0.0, "length": 9, "success": 0.0, "visited_rooms": [1, 4]}])
    assert metrics["env/success"] == 0.5 and metrics["env/visited_rooms"] == 3.0
    restored = EpisodeStats()
    restored.load_state_dict(stats.state_dict())
    assert restored.add([])["env/success"] == 0.5


def test_headless_rendering_needs_no_display_and_a_failing_renderer_is_a_clear_error(tmp_path):
    code = (
        "from curiosity.envs.maze_world import NineRoomMaze; e = NineRoomMaze(); o, _ = e.reset(seed=0); "
        "print(o.shape, float(o.std()) > 5)"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYGLET_HEADLESS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.stdout.strip() == "(84, 84, 3) True", out.stderr[-2000:]
    # A real failure: pyglet told not to go headless, and no display to fall back on.
    out = cli(["env=maze", "scale=smoke"], cwd=tmp_path, env={**env, "PYGLET_HEADLESS": "0"})
    said = out.stdout + out.stderr
    assert out.returncode == 2
    assert "the 3-D renderer could not start (NoSuchDisplayException" in said
    assert "install.sh" in said and "xvfb-run" in said


def test_bad_maze_options_are_clear_errors(compose_cfg):
    with pytest.raises(ConfigError, match=r"env.room_size=2.0 must be >= 3"):
        validate(compose_cfg(["env=maze", "env.room_size=2"]))
    with pytest.raises(ConfigError, match=r"env.max_episode_steps=0 must be >= 1"):
        validate(compose_cfg(["env=maze", "env.max_episode_steps=0"]))


# -- any Gymnasium env by id ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cfg,actions",
    [
        (GymConfig(id="MiniWorld-FourRooms-v0"), 3),  # a MiniWorld built-in
        (GymConfig(id="ALE/Pong-v5"), 6),  # another package's env: ale-py
        (GymConfig(id="curiosity/MazeTV-v0"), 5),  # this project's maze, as any user would make it
        (GymConfig(id="CartPole-v1"), 2),  # vector observations: the pixels come from render()
    ],
)
def test_the_generic_family_gives_the_pixel_contract(cfg, actions):
    validate_env(cfg)
    env = env_fn(cfg)()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and env.action_space.n == actions
    obs, *_ = env.step(0)
    assert obs.std() > 1  # an image, not a blank
    env.close()


def test_continuous_actions_are_binned_per_dimension():
    env = env_fn(GymConfig(id="MountainCarContinuous-v0", action_bins=5))()
    binned = next(w for w in _chain(env) if hasattr(w, "table"))
    assert env.action_space.n == 5
    np.testing.assert_allclose(binned.table.ravel(), [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert binned.action(4)[0] == 1.0
    env.close()
    two_d = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
    from curiosity.envs.gym_env import BinnedActions

    class Stub(gym.Env):
        action_space = two_d
        observation_space = gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)

    table = BinnedActions(Stub(), 3).table
    assert table.shape == (9, 2) and table[5].tolist() == [0.0, 2.0]  # row-major: dim 0 slowest


def _chain(env):
    chain = [env]
    while hasattr(chain[-1], "env"):
        chain.append(chain[-1].env)
    return chain


@pytest.mark.parametrize(
    "overrides,message",
    [
        (["env=gym"], "env=gym needs env.id=<a registered Gymnasium id>"),
        (
            ["env=gym", "env.id=MiniWorld-FourRoom-v0"],
            "unknown Gymnasium env env.id='MiniWorld-FourRoom-v0'. Did you mean MiniWorld-FourRooms-v0",
        ),
        (["env=gym", "env.id=MountainCarContinuous-v0"], "has continuous actions Box.*set env.action_bins=<n >= 2>"),
        (
            ["env=gym", "env.id=MountainCarContinuous-v0", "env.action_bins=1"],
            "env.action_bins=1 must be 0 \\(discrete actions\\) or >= 2",
        ),
        (["env=gym", "env.id=ALE/Pong-v5", "env.action_bins=3"], "has discrete actions; drop it"),
        (["env=gym", "env.id=test/VectorOnly-v0"], "not an image, and cannot render rgb_array frames"),
    ],
)
def test_generic_family_bad_input(compose_cfg, overrides, message):
    if "test/VectorOnly-v0" not in gym.registry:
        gym.register("test/VectorOnly-v0", entry_point=VectorOnly)
    with pytest.raises(ConfigError, match=message):
        validate(compose_cfg(overrides))


class VectorOnly(gym.Env):
    """Vector observations and no rgb_array rendering: nothing to see."""

    metadata = {"render_modes": ["ansi"]}
    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Discrete(2)


# -- end to end ---------------------------------------------------------------------------------------------

SMOKE = ["scale=smoke", "seed=0", "env.max_episode_steps=40", "progress=false", "hydra/launcher=basic",
         "scale.num_envs=4", "scale.num_steps=32", "scale.total_steps=256", "agent.num_minibatches=2",
         "agent.update_epochs=1"]  # fmt: skip


def sweep(name, *extra, cwd):
    return run_sweep(name, *SMOKE, *extra, cwd=cwd)


@pytest.mark.slow
def test_maze_runs_with_and_without_the_tv_finish_into_mlflow_with_the_maze_metrics(compose_cfg, store):
    # The issue's commands, trained in this process (the CLI and the launcher: the sweeps below, test_train.py).
    for extra in ([], ["env.tv=true", "video.enabled=true", "video.max_steps=30"]):
        args = ["env=maze", "agent=ext_int", "feat=rf", "scale=smoke", "env.max_episode_steps=30", "threads=1", *extra]
        assert train(validate(compose_cfg(args))) == "finished"
    client = MlflowClient(store)
    runs = client.search_runs([client.get_experiment_by_name("curiosity").experiment_id])
    by_env = {r.data.tags["env"]: r for r in runs}
    assert sorted(by_env) == ["Maze", "MazeTV"] and all(r.info.status == "FINISHED" for r in runs)
    tv = by_env["MazeTV"].data.metrics
    assert tv["env/success"] == 0.0 and tv["env/rooms_per_episode"] >= 1 and tv["env/tv_presses"] > 0
    assert "env/tv_presses" not in by_env["Maze"].data.metrics
    assert any(a.path == "video/agent.mp4" for a in client.list_artifacts(by_env["MazeTV"].info.run_id, "video"))


@pytest.mark.slow
def test_the_maze_and_noisy_tv_sweeps_run_at_smoke_scale_and_their_figures_regenerate(tmp_path, store):
    study = load_study(sweep("maze", "agent=extrinsic,ext_int", "feat=rf", cwd=tmp_path), store)
    assert sorted(study.finished().method) == ["ext_int", "extrinsic"]
    fig = figures.panels(study, "ext/return_mean")
    [ax] = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "Maze" and len(ax.get_lines()) == 2
    assert figures.panels(study, "env/success") is not None

    name = sweep("noisy_tv", "feat=rf", cwd=tmp_path)
    tv = load_study(name, store)
    # The TV-off cell is the maze sweep's ext_int/rf run: found finished, not trained again, counted here too.
    assert sorted(tv.finished().env) == ["Maze", "MazeTV"] and not [i for i in tv.issues if "missing" in i]
    assert tv.finished().set_index("env").loc["Maze", "run_id"] in set(study.finished().run_id)
    fig = figures.panels(tv, "env/tv_presses")
    assert [a.get_title() for a in fig.axes if a.get_visible()] == ["MazeTV"]
    assert analysis_main([name, "--out", str(tmp_path / "report"), "--cache", str(tmp_path / "cache")]) == 0
    made = {p.name for p in (tmp_path / "report").iterdir()}
    assert {"returns.png", "success.png", "maze_rooms.png", "tv_presses.png"} <= made
