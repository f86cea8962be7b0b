"""curiosity/envs/pong2p.py: one agent on both paddles, a joint action (docs/authors-code.md §5.3)."""

from __future__ import annotations

import numpy as np

from curiosity.envs import env_fn
from curiosity.envs.pong2p import JointPong, Pong2PConfig, joint_to_players


def test_joint_action_is_the_product_of_both_paddles():
    assert joint_to_players(0) == (0, 0)
    assert joint_to_players(6) == (1, 0) and joint_to_players(1) == (0, 1)
    assert joint_to_players(35) == (5, 5)
    assert {joint_to_players(a) for a in range(36)} == {(i, j) for i in range(6) for j in range(6)}


class FakeParallel:
    def __init__(self):
        self.sent = []

    def reset(self, seed=None):
        return {"first_0": np.zeros((210, 160, 3), np.uint8), "second_0": None}, {}

    def step(self, actions):
        self.sent.append(actions)
        obs = {"first_0": np.ones((210, 160, 3), np.uint8), "second_0": None}
        return (
            obs,
            {"first_0": 1.0, "second_0": -1.0},
            {"first_0": False, "second_0": False},
            {"first_0": False, "second_0": True},
            {},
        )


def test_joint_pong_sends_each_paddle_its_action_and_drops_the_reward():
    env = JointPong.__new__(JointPong)
    env._env = FakeParallel()
    env.reset()
    _, reward, terminated, truncated, _ = env.step(13)
    assert env._env.sent == [{"first_0": 2, "second_0": 1}]
    assert reward == 0.0 and terminated and not truncated  # either agent's end ends the episode


def test_pong2p_env():
    env = env_fn(Pong2PConfig())()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and env.action_space.n == 36
    # Spy on the game's own rewards: play until a point is scored, and see that none reaches the agent.
    game = env.unwrapped._env
    raw, game_step = [], game.step

    def spying_step(actions):
        out = game_step(actions)
        raw.append(out[1]["first_0"])
        return out

    game.step = spying_step
    rng = np.random.default_rng(0)
    ours = []
    while not any(raw) and len(raw) < 4000:
        ours.append(env.step(int(rng.integers(36)))[1])
    assert any(raw), "no point was scored in 4000 frames"
    assert set(ours) == {0.0}
    env.close()
