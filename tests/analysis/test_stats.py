"""analysis/stats.py: each statistic against a hand computation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import stats


@pytest.mark.xdist_group("analysis")
def test_mean_and_standard_error():
    mean, se, n = stats.mean_se(np.array([[4.0, 1.0], [2.0, np.nan]]))
    assert mean.tolist() == [3.0, 1.0] and n.tolist() == [2, 1]
    assert se[0] == pytest.approx(math.sqrt(2.0) / math.sqrt(2.0))  # std(4, 2; ddof=1) / sqrt(2) = 1
    assert math.isnan(se[1])  # one seed: no band, rather than a band of zero


@pytest.mark.xdist_group("analysis")
def test_interpolate_never_extrapolates():
    out = stats.interpolate(np.array([10.0, 20.0]), np.array([1.0, 3.0]), np.array([5.0, 10.0, 15.0, 20.0, 25.0]))
    assert np.isnan(out[0]) and np.isnan(out[4]) and out[1:4].tolist() == [1.0, 2.0, 3.0]


@pytest.mark.xdist_group("analysis")
def test_iqm_drops_a_quarter_at_each_end():
    assert stats.iqm(np.arange(8.0)) == pytest.approx(np.mean([2, 3, 4, 5]))
    assert stats.iqm(np.array([1.0, 2.0, 3.0, 100.0])) == pytest.approx(2.5)
    assert stats.iqm(np.array([1.0, 2.0, 3.0])) == pytest.approx(2.0)  # floor(0.75) = 0 dropped: the mean


@pytest.mark.xdist_group("analysis")
def test_stratified_bootstrap_resamples_within_games():
    point, low, high = stats.stratified_bootstrap_ci({"a": np.array([1.0, 1.0]), "b": np.array([5.0, 5.0])}, reps=200)
    assert (point, low, high) == (3.0, 3.0, 3.0)  # each game keeps its own runs: no variation possible
    point, low, high = stats.stratified_bootstrap_ci(
        {"a": np.array([0.0, 1.0]), "b": np.array([0.0, 1.0])}, np.mean, reps=4000
    )
    assert point == 0.5 and low == 0.0 and high == 1.0  # 4 draws of {0,1}: mean in {0, .25, .5, .75, 1}


@pytest.mark.xdist_group("analysis")
def test_the_bootstrap_draws_what_a_loop_over_resamples_and_games_draws_to_the_digit():
    rng = np.random.default_rng(7)
    scores = {g: rng.normal(size=n) for g, n in zip("abcdef", [3, 1, 2, 3, 5, 3], strict=True)}
    loop = np.random.default_rng(3)  # the definition: one resample at a time, game by game
    games = list(scores.values())
    resampled = [stats.iqm(np.concatenate([g[loop.integers(0, len(g), len(g))] for g in games])) for _ in range(500)]
    want = (stats.iqm(np.concatenate(games)), *np.percentile(resampled, [2.5, 97.5]))
    got = stats.stratified_bootstrap_ci(scores, reps=500, seed=3)
    # The same draws; a row's mean may round in the last bit (numpy sums a row of a matrix in another order).
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15) and [f"{v:.6f}" for v in got] == [f"{v:.6f}" for v in want]
    assert stats.iqm(np.arange(8.0).reshape(1, 8), axis=-1).tolist() == [3.5]


@pytest.mark.xdist_group("analysis")
def test_probability_of_improvement_counts_ties_as_half():
    x = {"a": np.array([1.0, 3.0]), "b": np.array([2.0])}
    y = {"a": np.array([2.0, 3.0]), "b": np.array([2.0])}
    # game a: pairs (1>2 no, 1>3 no, 3>2 yes, 3=3 half) = 1.5/4; game b: tie = 0.5
    assert stats.probability_of_improvement(x, y) == pytest.approx((1.5 / 4 + 0.5) / 2)


@pytest.mark.xdist_group("analysis")
def test_normalize():
    assert stats.normalize(np.array([1.0, 3.0, 5.0]), random=1.0, best=5.0).tolist() == [0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="no 0-to-1 scale"):
        stats.normalize(np.array([1.0]), random=5.0, best=5.0)  # random is the best: undefined, not raw points
