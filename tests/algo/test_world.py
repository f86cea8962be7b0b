"""curiosity/algo/world.py: a world of one rank computes exactly what a single process always has, and
2 ranks of E/2 envs make the same update as 1 rank of E envs (gloo, two real processes).

Same update means: the same rollout (its envs split between the ranks), the same initial weights, and
each step's minibatch the union of the ranks' (ranks shuffle their own envs, as the reference's
processes do; the one-rank run is given the union as its order). Then the weights after the update
agree within float32 rounding, and every logged statistic of the reward agrees.
"""

from __future__ import annotations

import dataclasses
import datetime

import numpy as np
import pytest
import torch
from torch import distributed as dist
from torch import multiprocessing as mp

from curiosity.algo.ppo import learn, make_optimizer
from curiosity.algo.reward import RewardNormalizer
from curiosity.algo.rollout import Rollout
from curiosity.algo.world import SOLO, RankLost, World
from curiosity.config import AgentConfig
from curiosity.schema import (
    INT_NORM_STD,
    INT_REWARD_MEAN,
    INT_REWARD_STD,
    PERF_REWARD_S,
    PERF_UPDATE_S,
    PPO_ADV_MEAN,
    PPO_RETURN_MEAN,
)
from tests.algo.rollouts import E, make_agent, real_rollout
from tests.servers import free_port

# Not vae: it samples its latent from the process' own random stream, which is a rank's own by design.
FEATS = ("rf", "idf")
CFG = AgentConfig(num_minibatches=2, update_epochs=2)  # 4 Adam steps: each of 4 envs (one process), 2 per rank
REWARD_STATS = (INT_REWARD_MEAN, INT_REWARD_STD, INT_NORM_STD, PPO_ADV_MEAN, PPO_RETURN_MEAN)
# Where the ranks' partial sums meet, float32 rounds differently than in one pass (a weight gradient summed
# over 2 envs twice rather than over 4 at once): ~1e-7 of the gradient. Adam moves every weight by about
# lr = 1e-4 per step whatever its gradient's size, so a component near 0 can carry that rounding into a
# visible share of a step. The bound is a tenth of one step; measured: 3.6e-7 (rf), 5.5e-7 (idf), with
# the 4 steps moving weights by up to 4.0e-4.
WEIGHT_ATOL = 1e-5


def envs_of(rollout: Rollout, envs: slice) -> Rollout:
    """The part of a rollout that a rank holding `envs` would have collected."""
    fields = {f.name: getattr(rollout, f.name) for f in dataclasses.fields(rollout)}
    part = {k: v[envs] for k, v in fields.items() if isinstance(v, torch.Tensor) and k != "last_values"}
    return Rollout(**part, last_values=rollout.last_values[envs])


class Interleaved:
    """The one-process shuffle whose minibatch j is the union of every rank's minibatch j."""

    def __init__(self, seeds: list[int], per_rank_batch: int):
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.m = per_rank_batch

    def permutation(self, n: int) -> np.ndarray:
        share = n // len(self.rngs)
        perms = [r * share + rng.permutation(share) for r, rng in enumerate(self.rngs)]
        return np.concatenate([p[j * self.m : (j + 1) * self.m] for j in range(share // self.m) for p in perms])


def one_update(feat: str, world: World, rng) -> tuple[dict, dict]:
    agent = make_agent(feat)
    rollout = real_rollout(make_agent(feat))
    mine = rollout if world.size == 1 else envs_of(rollout, world.share(E))
    metrics = learn(agent, make_optimizer(agent, CFG.lr), RewardNormalizer(CFG.gamma), mine, CFG, rng, world)
    return {k: v.clone() for k, v in agent.state_dict().items()}, metrics


def rank_process(rank: int, port: int, out: dict) -> None:
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2,
                            timeout=datetime.timedelta(seconds=60))  # fmt: skip
    torch.set_num_threads(1)
    world = World(rank, 2)
    for feat in FEATS:
        out[(feat, rank)] = one_update(feat, world, np.random.default_rng(100 + rank))
    dist.destroy_process_group()


@pytest.fixture(scope="module")
def two_ranks():
    with mp.Manager() as manager:
        out = manager.dict()
        mp.spawn(rank_process, args=(free_port(), out), nprocs=2, join=True)
        return dict(out)


@pytest.mark.parametrize("feat", FEATS)
def test_two_ranks_of_half_the_envs_make_the_update_of_one_rank_of_all(two_ranks, feat):
    torch.set_num_threads(1)
    weights, metrics = one_update(feat, SOLO, Interleaved([100, 101], per_rank_batch=E // 2 // CFG.num_minibatches))
    (w0, m0), (w1, m1) = two_ranks[(feat, 0)], two_ranks[(feat, 1)]
    moved = 0
    for name, w in weights.items():
        assert torch.equal(w0[name], w1[name]), name  # the ranks hold one model
        assert torch.allclose(w0[name], w, rtol=0, atol=WEIGHT_ATOL), (name, (w0[name] - w).abs().max())
        moved += not torch.equal(w, make_agent(feat).state_dict()[name])
    assert moved  # the update changed weights: the comparison is not of two untouched models
    timings = {PERF_REWARD_S, PERF_UPDATE_S}  # each rank's own clock
    assert {k: v for k, v in m0.items() if k not in timings} == {k: v for k, v in m1.items() if k not in timings}
    for key in REWARD_STATS:  # float64 sums of float32 numbers (one pass): equal to float32's precision
        assert m0[key] == pytest.approx(metrics[key], rel=1e-6), key


def test_the_order_that_interleaves_the_ranks_is_a_permutation_of_whole_minibatches():
    order = Interleaved([1, 2], per_rank_batch=2).permutation(8)
    assert sorted(order) == list(range(8))
    assert all(sorted(order[j : j + 4])[1] < 4 <= sorted(order[j : j + 4])[2] for j in (0, 4))  # 2 of each rank


def test_one_rank_computes_what_a_single_process_always_has():
    x = torch.randn(5, 7)
    assert SOLO.mean(x) is not None and torch.equal(SOLO.mean(x), x.mean())
    assert torch.equal(SOLO.std(x), x.std(unbiased=False)) and torch.equal(SOLO.var(x), x.var(unbiased=False))
    assert SOLO.average({"a": 1.5}) == {"a": 1.5} and SOLO.gather(3) == [3] and SOLO.from_leader("x") == "x"
    assert World(1, 4).share(8) == slice(2, 4) and SOLO.share(8) == slice(0, 8) and not World(1, 2).leader


def test_a_failed_collective_is_a_lost_rank_not_a_crash():
    def peer_gone():
        raise RuntimeError("[gloo/transport/tcp/pair.cc:537] Read error [127.0.0.1]:1234: Connection reset by peer")

    from curiosity.algo.world import collective

    with pytest.raises(RankLost, match="rank lost: the gradient all-reduce failed .*Connection reset by peer"):
        with collective("the gradient all-reduce"):
            peer_gone()
