"""Juggling and the Ant on PyBullet: physics, bounce counting, action mappings, the follow camera, runs."""

import numpy as np
import pytest
from mlflow import MlflowClient

from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from curiosity.config import ConfigError
from curiosity.envs import action_heads, ant, juggling
from curiosity.envs.ant import AntConfig
from curiosity.envs.juggling import JugglingConfig
from curiosity.envs.juggling_world import BALL_RADIUS, HALF_LENGTH, HALF_WIDTH, JugglingTable
from curiosity.envs.wrappers import BinnedActions, BinnedHeads
from curiosity.run.trainer import train
from curiosity.schema import run_key
from curiosity.study.configstore import paper_envs
from curiosity.study.validation import validate
from tests.conftest import ROOT, cli, compose_config, run_sweep

STILL = np.zeros(2)


@pytest.fixture
def table():
    env = JugglingTable(max_lost=100)
    env.reset(seed=0)
    yield env
    env.close()


def place(env, ball, xy, velocity):
    env._p.resetBasePositionAndOrientation(ball, [*xy, BALL_RADIUS], [0, 0, 0, 1])
    env._p.resetBaseVelocity(ball, [*velocity, 0], [0, 0, 0])


def velocity(env, ball):
    return env._p.getBaseVelocity(ball)[0]


# -- Juggling ---------------------------------------------------------------------------------------------


def test_a_ball_hit_by_the_paddle_bounces_back_and_is_counted_once(table):
    x, y = table.paddle_position()
    first, second = table.balls
    place(table, first, (x, y + 0.4), (0.0, -1.5))
    place(table, second, (HALF_WIDTH - 0.1, HALF_LENGTH - 0.1), (0.0, 0.0))  # far away, sliding down slowly
    rewards = [table.step(STILL)[1] for _ in range(40)]
    assert sum(rewards) == 1 and table.bounces == 1
    assert velocity(table, first)[1] > 0.5  # it left the paddle up the table
    assert table.lost == 0


def test_walls_bounce_balls_back_and_are_not_counted(table):
    first, second = table.balls
    place(table, first, (HALF_WIDTH - 0.3, 0.5), (2.0, 0.0))  # towards the right wall
    place(table, second, (0.0, HALF_LENGTH - 0.3), (0.0, 2.0))  # towards the far wall
    for _ in range(10):
        table.step(STILL)
    assert velocity(table, first)[0] < -1.0 and velocity(table, second)[1] < 0
    assert table.bounces == 0


def test_a_ball_past_the_paddle_is_lost_and_re_served_and_the_episode_ends_after_max_lost():
    env = JugglingTable(max_lost=2)
    env.reset(seed=1)
    first, second = env.balls
    for _ in range(15):  # the paddle to the far left
        env.step(np.array([-1.0, 0.0]))
    place(env, first, (0.6, -HALF_LENGTH + 0.3), (0.0, -2.0))
    place(env, second, (0.0, HALF_LENGTH - 0.1), (0.0, 0.0))
    for _ in range(10):
        _, _, terminated, _, info = env.step(STILL)
        if info["lost"]:
            break
    assert info["lost"] == 1 and not terminated
    assert env.ball_position(first)[1] == pytest.approx(HALF_LENGTH - 0.15, abs=0.1)  # served from the far end
    place(env, second, (0.6, -HALF_LENGTH + 0.3), (0.0, -2.0))
    for _ in range(10):
        _, _, terminated, _, info = env.step(STILL)
        if terminated:
            break
    assert terminated and info["lost"] == 2
    env.close()


def test_random_play_keeps_every_ball_on_the_table():
    env = JugglingTable()
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(1500):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2))
        for ball in env.balls:
            x, y, z = env.ball_position(ball)
            assert abs(x) < HALF_WIDTH and -HALF_LENGTH - 0.2 < y < HALF_LENGTH and abs(z - BALL_RADIUS) < 0.02
        if terminated or truncated:
            episodes += 1
            env.reset()
    assert episodes >= 3  # a random paddle loses balls
    env.close()


def test_25_actions_map_to_the_paddles_velocity_command_and_move_it():
    env = juggling.make_env(JugglingConfig())
    assert env.action_space.n == 25 and action_heads(env) == (25,)
    binned = env.env.env.env  # FrameStack -> ProcessFrame84 -> JugglingStats -> BinnedActions
    assert isinstance(binned, BinnedActions)
    values = [-1.0, -0.5, 0.0, 0.5, 1.0]
    for a in range(25):
        assert binned.action(a).tolist() == [values[a // 5], values[a % 5]]
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8 and obs.std() > 5
    world = env.unwrapped
    x0, y0 = world.paddle_position()
    for _ in range(5):
        env.step(24)  # (+1, +1): right and up the table
    x1, y1 = world.paddle_position()
    assert x1 - x0 > 0.1 and y1 - y0 > 0.1
    env.close()


def test_bad_juggling_and_ant_options_are_clear_errors(compose_cfg):
    with pytest.raises(ConfigError, match=r"env.action_bins=1: the paddle command needs at least 2"):
        validate(compose_cfg(["env=juggling", "env.action_bins=1"]))
    with pytest.raises(ConfigError, match=r"env.tilt_degrees=0.0 must be in \(0, 30\]"):
        validate(compose_cfg(["env=juggling", "env.tilt_degrees=0"]))
    with pytest.raises(ConfigError, match=r"env.action_bins=1: each joint needs at least 2"):
        validate(compose_cfg(["env=ant", "env.action_bins=1"]))
    with pytest.raises(ConfigError, match=r"env.camera_distance=0.0 must be > 0"):
        validate(compose_cfg(["env=ant", "env.camera_distance=0"]))


def test_an_unknown_option_or_a_broken_pybullet_stops_before_training(tmp_path):
    out = cli(["env=juggling", "scale=smoke", "env.paddles=2"], cwd=tmp_path)
    assert out.returncode != 0 and "paddles" in out.stderr and "Traceback" not in out.stderr
    # PyBullet unimportable, as in a broken install: a one-line error, nothing trained, no run made.
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "pybullet.py").write_text("raise ImportError('libpybullet could not be loaded')\n")
    out = cli(["env=ant", "scale=smoke"], cwd=tmp_path, env={**__import__("os").environ, "PYTHONPATH": str(broken)})
    said = out.stdout + out.stderr
    assert out.returncode == 2, said[-2000:]
    assert "env=ant needs PyBullet (libpybullet could not be loaded); run `bash install.sh`" in said
    assert not (tmp_path / "mlflow.db").exists()


# -- the Ant ----------------------------------------------------------------------------------------------


def test_the_ants_actions_are_one_head_per_joint():
    env = ant.make_env(AntConfig(action_bins=3))
    assert action_heads(env) == (3,) * 8 and env.action_space.n == 3**8
    heads = env.env.env.env  # FrameStack -> ProcessFrame84 -> AntStats -> BinnedHeads
    assert isinstance(heads, BinnedHeads)
    assert heads.action(0).tolist() == [-1.0] * 8 and heads.action(3**8 - 1).tolist() == [1.0] * 8
    digits = [2, 0, 1, 1, 0, 2, 2, 1]  # joint 0 most significant
    index = int(np.ravel_multi_index(digits, (3,) * 8))
    assert heads.action(index).tolist() == [[-1.0, 0.0, 1.0][d] for d in digits]
    env.close()


def dark_centroid(frame):
    ys, xs = np.nonzero(frame < 100)  # the ant is dark grey; the floor's checks are light grey and white
    return np.array([xs.mean(), ys.mean()]), len(xs)


def test_the_camera_follows_the_ant_down_the_track():
    env = ant.make_env(AntConfig())
    obs, _ = env.reset(seed=0)
    before, n_before = dark_centroid(obs[-1])
    robot = env.unwrapped.robot
    pos, orn = robot.robot_body.get_pose()[:3], robot.robot_body.get_pose()[3:]
    robot.robot_body.reset_pose([pos[0] + 5.0, pos[1], pos[2]], orn)  # 5 m along the track
    obs, *_ = env.step(0)
    after, n_after = dark_centroid(obs[-1])
    assert n_before > 30 and n_after > 30
    assert np.abs(after - before).max() < 8  # still in the middle of the picture
    assert robot.body_real_xyz[0] > pos[0] + 4.5
    env.close()


# -- end to end ---------------------------------------------------------------------------------------------

SHORT = ["scale=smoke", "env.max_episode_steps=10", "progress=false"]


@pytest.mark.slow
def test_juggling_and_ant_runs_finish_into_mlflow_with_their_metrics_and_a_video(compose_cfg, store):
    # The commands, trained in this process (the CLI and the launcher: the sweeps below, test_train.py).
    video = ["video.enabled=true", "video.max_steps=30", "threads=1"]
    for args in (["env=juggling", "feat=rf"], ["env=ant", "feat=idf"]):  # idf: the inverse head over 8 heads
        assert train(validate(compose_cfg([*args, *SHORT, *video]))) == "finished"
    client = MlflowClient(store)
    experiment = client.get_experiment_by_name("curiosity").experiment_id
    runs = {r.data.tags["env"]: r for r in client.search_runs([experiment])}
    assert sorted(runs) == ["Ant", "Juggling"] and all(r.info.status == "FINISHED" for r in runs.values())
    jug, walk = runs["Juggling"].data.metrics, runs["Ant"].data.metrics
    assert {"env/bounces", "env/balls_lost", "ext/rollout_reward"} <= set(jug)
    assert jug["env/bounces"] == jug["ext/return_mean"]  # the extrinsic return counts bounces
    assert {"env/distance", "env/displacement", "ext/length_mean"} <= set(walk) and walk["loss/aux"] > 0
    for run in runs.values():
        [mp4] = client.list_artifacts(run.info.run_id, "video")
        assert mp4.path == "video/agent.mp4" and mp4.file_size > 1000


def dry_run_lines(name, *overrides, cwd):
    out = cli(["-cd", str(ROOT / "sweeps"), "-cn", name, "dry_run=true", "hydra/launcher=basic", *overrides], cwd=cwd)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout, {line.split()[1]: line for line in out.stdout.splitlines() if line.startswith("dry-run ")}


def test_the_paper_envs_are_the_54_at_their_familys_settings(compose_cfg):
    envs = paper_envs()
    assert len(envs) == 54 and len([e for e, (kind, _) in envs.items() if kind == "atari"]) == 48
    assert {"Mario", "Pong2P", "Juggling", "Ant", "Maze", "MazeTV"} <= set(envs)
    jug = validate(compose_cfg(["+paper_env=Juggling", "scale=laptop"]))
    assert (jug.env.kind, jug.scale.num_envs, jug.agent.update_epochs) == ("juggling", 32, 6)
    assert jug.scale.total_steps == 122_880  # the budget stays the preset's
    tv = validate(compose_cfg(["+paper_env=MazeTV"]))
    assert tv.env.tv and (tv.scale.num_envs, tv.scale.num_steps) == (32, 512)
    assert tv.agent.update_epochs == 8 and tv.feat.batchnorm
    alien = validate(compose_cfg(["+paper_env=Alien"]))
    assert (alien.env.game, alien.scale.num_envs, alien.agent.update_epochs) == ("Alien", 128, 3)
    with pytest.raises(Exception, match=r"(?s)paper_env/Pitfall.*Available options"):
        compose_cfg(["+paper_env=Pitfall"])


@pytest.mark.slow
def test_both_sweeps_preview_and_run_at_smoke_scale_and_their_figures_regenerate(tmp_path, store):
    said, study = dry_run_lines("paper54", cwd=tmp_path)
    labels = {f"env={e}" for e in paper_envs()} - {"env=Mario"} | {"env=Mario-1-1"}  # Mario is labelled by level
    assert "sweep: 54 jobs: 54 new" in said and set(study) == labels
    assert "num_envs=32" in study["env=MazeTV"] and "num_envs=128" in study["env=Zaxxon"]
    for name in ("juggling", "ant"):
        # The family sweep's cell and the study's are one run: the same run_key.
        cell = run_key(validate(compose_config(["seed=0", "feat=rf"], sweep=name)))
        assert f"run_key={cell} " in study[f"env={name.capitalize()}"] + " "
    # The sweep files set the paper's scale, which scale=smoke does not override: each key is set here.
    smoke = [*SHORT, "seed=0", "hydra/launcher=basic", "scale.num_envs=4", "scale.num_steps=32",
             "scale.total_steps=256", "agent.num_minibatches=2", "agent.update_epochs=2"]  # fmt: skip
    for name, expected in (("juggling", {"bounces.png", "rollout_bounces.png"}), ("ant", {"distance.png"})):
        sweep = run_sweep(name, *smoke, cwd=tmp_path)
        assert sorted(load_study(sweep, store).finished().method) == ["idf", "rf"]
        report = tmp_path / name
        assert analysis_main([sweep, "--out", str(report), "--cache", str(tmp_path / "cache")]) == 0
        assert expected | {"episode_lengths.png"} <= {p.name for p in report.iterdir()}
