"""Statistics over training seeds: rliable's IQM, stratified bootstrap and probability of improvement."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest

from baselines.stats import (
    episode_and_seed_bootstrap_ci,
    iqm,
    performance_profile,
    probability_of_improvement,
    stratified_bootstrap_ci,
)


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    """IQM of 1..8 drops 1, 2 and 7, 8: the mean of 3..6; an outlier outside the middle half changes nothing."""
    assert iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)
    assert iqm(np.array([3.0, 4.0, 5.0, 6.0, 1.0, 2.0, 7.0, 1e9])) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="at least one"):
        iqm(np.array([]))


def test_probability_of_improvement_counts_pairs_per_task_and_ties_half() -> None:
    """P(X < Y) averages, over tasks, the share of (x run, y run) pairs with x below y; a tie counts 1/2."""
    x = np.array([[1.0, 5.0], [3.0, 5.0]])
    y = np.array([[2.0, 5.0]])
    # task 0: pairs (1<2) and (3>2) -> 1/2; task 1: two ties -> 1/2.
    assert probability_of_improvement(x, y) == pytest.approx(0.5)
    assert probability_of_improvement(np.zeros((1, 3)), np.ones((1, 3))) == 1.0
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.zeros((1, 2)), np.zeros((1, 3)))


def test_the_bootstrap_resamples_runs_within_each_task() -> None:
    """Every replicate draws each task's entries from that task's column; one run gives the point itself."""
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
    seen = []
    rng = np.random.default_rng(0)
    stratified_bootstrap_ci(scores, rng, statistic=lambda m: seen.append(m.copy()) or 0.0, reps=50)
    for m in seen:
        assert set(m[:, 0]) <= {1.0, 2.0, 3.0} and set(m[:, 1]) <= {10.0, 20.0, 30.0}
    one = np.array([[1.0, 2.0, 3.0, 4.0]])
    assert stratified_bootstrap_ci(one, np.random.default_rng(1)) == (iqm(one), iqm(one))


def test_the_interval_covers_the_true_iqm_about_95_percent_of_the_time() -> None:
    """On runs drawn from a known distribution the 95 % interval holds the population IQM in most trials."""
    rng = np.random.default_rng(3)
    truth = iqm(np.random.default_rng(99).normal(size=2_000_000))  # population IQM of N(0, 1) is 0
    hits = 0
    trials = 60
    for _ in range(trials):
        low, high = stratified_bootstrap_ci(rng.normal(size=(10, 20)), rng, reps=300)
        hits += low <= truth <= high
    assert hits / trials >= 0.8


def _clustered(rng: np.random.Generator, episode_sd: float, runs: int = 3, tasks: int = 20) -> np.ndarray:
    """Scores of ``runs`` seeds on ``tasks`` episodes: 1 + an episode's offset + a run's noise (both symmetric).

    The population of such scores is symmetric about 1, so its IQM is exactly 1.
    """
    return 1.0 + episode_sd * rng.normal(size=(1, tasks)) + 0.1 * rng.normal(size=(runs, tasks))


def _coverage(interval: Callable[..., tuple[float, float]], episode_sd: float, trials: int = 150) -> float:
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(trials):
        low, high = interval(_clustered(rng, episode_sd), rng, reps=300)
        hits += low <= 1.0 <= high
    return hits / trials


def test_the_episode_and_seed_interval_covers_the_iqm_of_the_scenario_distribution() -> None:
    """With episodes that differ, resampling episodes and seeds covers the population IQM about 95 % of the time,
    while the seeds-only interval (episodes held fixed) covers it far less often: it is about these episodes."""
    both = _coverage(episode_and_seed_bootstrap_ci, episode_sd=0.5)
    seeds_only = _coverage(stratified_bootstrap_ci, episode_sd=0.5)
    assert 0.85 <= both <= 1.0
    assert seeds_only <= 0.5


def test_the_seeds_only_interval_covers_the_iqm_when_episodes_do_not_differ() -> None:
    """With no episode offset (every episode a draw of the same distribution) both intervals cover the IQM."""
    assert _coverage(stratified_bootstrap_ci, episode_sd=0.0) >= 0.85
    assert _coverage(episode_and_seed_bootstrap_ci, episode_sd=0.0) >= 0.85


def test_the_episode_and_seed_bootstrap_draws_whole_episodes() -> None:
    """Every replicate's column is one of the original columns' entries: episodes are drawn whole, seeds within them."""
    scores = np.array([[1.0, 10.0, 100.0], [2.0, 20.0, 200.0]])
    seen: list[np.ndarray] = []
    episode_and_seed_bootstrap_ci(scores, np.random.default_rng(0), statistic=lambda m: seen.append(m.copy()) or 0.0)
    columns = [set(scores[:, j]) for j in range(3)]
    sources = []
    for m in seen:
        source = [next(k for k, c in enumerate(columns) if set(m[:, j]) <= c) for j in range(3)]
        sources.append(source)
    assert any(len(set(source)) < 3 for source in sources)  # some replicates draw an episode twice


def test_performance_profile_is_the_share_at_or_below_each_threshold() -> None:
    """Thresholds 0, 1, 2, 3 over errors {1, 2, 2, 3} give 0, 1/4, 3/4, 1."""
    profile = performance_profile(np.array([[1.0, 2.0], [2.0, 3.0]]), [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(profile, [0.0, 0.25, 0.75, 1.0])
    assert all(a <= b for a, b in itertools.pairwise(profile))
