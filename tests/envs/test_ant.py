"""curiosity/envs/ant.py: one action head per joint, and a camera that follows the ant."""

from __future__ import annotations

import numpy as np

from curiosity.envs import action_heads, ant
from curiosity.envs.ant import AntConfig
from curiosity.envs.wrappers import BinnedHeads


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
