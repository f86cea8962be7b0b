"""Super Mario Bros and two-player Pong: env semantics, transfer initialisation, end-to-end sweeps."""

import numpy as np
import pytest
import torch
from mlflow import MlflowClient

from analysis import figures
from analysis.load import load_study
from curiosity.config import ConfigError
from curiosity.envs import env_fn, validate_env
from curiosity.envs.mario import ACTIONS, MarioConfig, XProgressReward
from curiosity.envs.pong2p import JointPong, Pong2PConfig, joint_to_players
from curiosity.envs.wrappers import FrameSkip
from curiosity.run.trainer import train
from curiosity.study.validation import validate
from tests.conftest import run_sweep


def wrappers(env):
    chain = [env]
    while hasattr(chain[-1], "env"):
        chain.append(chain[-1].env)
    return chain


# -- Mario -------------------------------------------------------------------------------------------


def test_mario_action_set_is_the_references_14_button_combinations():
    env = env_fn(MarioConfig())()
    assert env.action_space.n == 14
    joypad = next(w for w in wrappers(env) if hasattr(w, "masks"))
    # NES bits: right 128, left 64, down 32, up 16, B 2, A 1
    assert joypad.masks == [0, 16, 32, 64, 128, 2, 1, 3, 66, 65, 67, 130, 129, 131]
    assert [len(c) for c in ACTIONS] == [1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 3, 2, 2, 3]
    skip = next(w for w in wrappers(env) if isinstance(w, FrameSkip))
    assert skip._skip == 4  # the last frame is kept (FrameSkip, tested in test_envs)
    env.close()


def test_mario_observation_is_a_cropped_84x84_gray_stack_detached_from_the_emulator():
    env = env_fn(MarioConfig())()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    retro = next(w for w in wrappers(env) if type(w).__name__ == "RetroScreen")
    assert retro.observation_space.shape == (224, 240, 3)
    first = obs.copy()
    for _ in range(5):
        env.step(4)
    np.testing.assert_array_equal(obs, first)  # later frames did not write into an earlier observation
    env.close()


def test_mario_episode_lasts_until_game_over_and_rewards_x_progress():
    env = env_fn(MarioConfig())()
    _, info = env.reset(seed=0)
    start_x, lives, total, steps = info["x_pos"], [info["life"]], 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(4)  # RIGHT into the first goomba, three times
        steps += 1
        assert reward >= 0
        total += reward
        lives.append(info["life"])
        if terminated or truncated:
            break
    assert terminated and info["is_game_over"]
    assert {2, 1} <= set(lives[:-1])  # deaths with lives left did not end the episode
    assert 0 < total <= info["x_pos_max"] - start_x  # x-progress, never more than the furthest x reached
    assert info["episode_extra"] == {"levels": ["1-1"]}
    env.close()


def test_mario_starts_at_the_named_level():
    env = env_fn(MarioConfig(level="1-3"))()
    _, info = env.reset(seed=0)
    assert (info["world"], info["stage"]) == (1, 3)
    with pytest.raises(ConfigError, match="unknown Mario level env.level='9-1'"):
        validate_env(MarioConfig(level="9-1"))


class LevelScript:
    """Infos of a scripted run: x positions on level 1-1, then on 1-2."""

    def __init__(self, steps):
        self.steps, self.i = steps, 0
        self.observation_space = self.action_space = None

    def reset(self, **kwargs):
        self.i = 0
        world, stage, x = self.steps[0]
        return None, {"world": world, "stage": stage, "x_pos": x}

    def step(self, action):
        self.i += 1
        world, stage, x = self.steps[self.i]
        return None, 0.0, self.i == len(self.steps) - 1, False, {"world": world, "stage": stage, "x_pos": x}


def test_x_progress_reward_and_levels_by_hand():
    steps = [(1, 1, 40), (1, 1, 50), (1, 1, 45), (1, 1, 60), (1, 2, 30), (1, 2, 35), (1, 2, 20)]
    env = XProgressReward.__new__(XProgressReward)
    env.env = LevelScript(steps)
    env._level, env._max_x, env._levels = None, 0, set()
    env.reset()
    rewards, info = [], {}
    for _ in range(len(steps) - 1):
        _, reward, _, _, info = env.step(0)
        rewards.append(reward)
    # furthest x: 50 (+10), 45 (no), 60 (+10); level change -> 0 and restart at 30; 35 (+5); 20 (no)
    assert rewards == [10.0, 0.0, 10.0, 0.0, 5.0, 0.0]
    assert info["episode_extra"] == {"levels": ["1-1", "1-2"]}


# -- two-player Pong ---------------------------------------------------------------------------------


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


# -- transfer ----------------------------------------------------------------------------------------


def smoke(compose_cfg, *extra):
    return validate(
        compose_cfg(["env=mario", "scale=smoke", "env_workers=0", "threads=1", "env.max_episode_steps=20", *extra])
    )


@pytest.mark.slow
def test_fine_tuning_starts_from_the_pretrained_weights_and_keeps_training(compose_cfg, store, tmp_path):
    assert train(smoke(compose_cfg, "env.level=1-1")) == "finished"
    assert train(smoke(compose_cfg, "env.level=1-2", "init_from=env.level:1-1")) == "finished"
    client = MlflowClient(store)
    exp = client.get_experiment_by_name("curiosity").experiment_id
    [pre] = client.search_runs([exp], "tags.env = 'Mario-1-1'")
    [fine] = client.search_runs([exp], "tags.env = 'Mario-1-2'")
    assert fine.data.tags["init_from_run"] == pre.info.run_id

    def agent_state(run):
        path = client.download_artifacts(run.info.run_id, run.data.tags["checkpoint"], str(tmp_path))
        return torch.load(path, weights_only=True)["agent"]

    a, b = agent_state(pre), agent_state(fine)
    # The observation statistics came with the weights (1-2 computes none of its own) ...
    assert torch.equal(a["obs_norm.mean"], b["obs_norm.mean"])
    # ... and the frozen random features are the pre-trained ones, while the policy trained on.
    rf = [k for k in a if k.startswith("features.")]
    assert rf and all(torch.equal(a[k], b[k]) for k in rf)
    assert not torch.equal(a["policy.logits.weight"], b["policy.logits.weight"])

    # The same start by run id, and by checkpoint file.
    path = client.download_artifacts(pre.info.run_id, pre.data.tags["checkpoint"], str(tmp_path / "ckpt"))
    for source in (pre.info.run_id, path):
        assert train(smoke(compose_cfg, "env.level=1-3", f"init_from={source}")) == "finished"


@pytest.mark.slow
def test_init_from_errors(compose_cfg, store):
    with pytest.raises(ConfigError, match="is not in this experiment; train it first"):
        train(smoke(compose_cfg, "env.level=1-2", "init_from=env.level:1-1"))
    atari = validate(compose_cfg(["scale=smoke", "env_workers=0", "env.max_episode_steps=20"]))
    assert train(atari) == "finished"
    run_id = (
        MlflowClient(store)
        .search_runs([MlflowClient(store).get_experiment_by_name("curiosity").experiment_id])[0]
        .info.run_id
    )
    with pytest.raises(ConfigError, match="its networks do not fit this run's"):
        train(smoke(compose_cfg, f"init_from={run_id}"))  # Breakout's 4 actions, Mario's 14
    with pytest.raises(ConfigError, match="valid: a run id"):
        validate(compose_cfg(["init_from=yesterday"]))
    with pytest.raises(ConfigError, match="env.lvl is not a key of env=mario"):
        validate(compose_cfg(["env=mario", "init_from=env.lvl:1-1"]))


# -- end to end: the sweeps at smoke scale, and their figures ----------------------------------------

# The sweep files' paper settings at smoke scale, two PPO epochs (plumbing: the figures, not the learning).
SMOKE = ["scale=smoke", "seed=0", "env.max_episode_steps=20", "progress=false", "hydra/launcher=basic",
         "agent.update_epochs=2"]  # fmt: skip


def sweep(name, *extra, cwd):
    return run_sweep(name, *SMOKE, *extra, cwd=cwd)


@pytest.mark.slow
def test_mario_and_pong_sweeps_run_and_their_figures_regenerate(tmp_path, store):
    sweep("mario_pretrain", "feat=rf", cwd=tmp_path)
    transfer = sweep("mario_transfer", "feat=rf", "env.level=1-2", cwd=tmp_path)
    study = load_study(transfer, store)
    assert sorted(study.finished().method) == ["rf", "rf from 1-1"]
    fig = figures.panels(study, "ext/return_mean")
    [ax] = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "Mario-1-2" and len(ax.get_lines()) == 2

    grid = ["scale.num_envs=4,8", "agent.num_minibatches=4", "scale.total_steps=256"]
    scaling = load_study(sweep("mario_scaling", *grid, cwd=tmp_path), store)
    assert sorted(scaling.finished().method) == ["rf (scale.num_envs=4)", "rf (scale.num_envs=8)"]
    fig = figures.panels(scaling, "ext/return_mean", x="grad_updates")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "gradient updates" and len(ax.get_lines()) == 2
    # 4 envs: 4 updates x 2 epochs x 4 minibatches; 8 envs: 2 updates of the same
    assert sorted(max(line.get_xdata()) for line in ax.get_lines()) == pytest.approx([2 * 2 * 4, 4 * 2 * 4])

    pong = load_study(sweep("pong2p", "feat=rf", cwd=tmp_path), store)
    fig = figures.panels(pong, "ext/length_mean")
    assert [a.get_title() for a in fig.axes if a.get_visible()] == ["Pong2P"]
    assert pong.finished().iloc[0]["ext/length_mean"] == pytest.approx(21.0)  # capped at 20 (+1) steps
