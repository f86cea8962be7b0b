"""curiosity/envs/juggling_world.py: the table's physics and bounce counting."""

from __future__ import annotations

import numpy as np
import pytest

from curiosity.envs.juggling_world import BALL_RADIUS, HALF_LENGTH, HALF_WIDTH, JugglingTable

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
