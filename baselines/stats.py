"""Statistics of learned results over training seeds: IQM, stratified bootstrap, probability of improvement.

The definitions are rliable's (Agarwal et al. 2021, "Deep RL at the edge of the
statistical precipice"), written here in numpy rather than taken from the
``rliable`` package, which would add ``arch``, ``scipy`` and ``seaborn`` to the
install for three small functions. Scores are errors (lower is better) in a
matrix of shape (runs, tasks): a run is a training seed, a task an evaluation
episode (a fixed (scenario, seed) pair).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from baselines.results import EpisodeResult

BOOTSTRAP_REPS = 2000
"""Bootstrap replicates for a confidence interval."""

CONFIDENCE = 0.95
"""Confidence level of the intervals."""


DIVERGED_SCORE = float(np.pi)
"""The score (rad) of a diverged episode: past divergence its RMS error covers only the periods
before it, so a fixed, large score ranks it below every episode that tracked."""


def episode_score(record: EpisodeResult) -> float:
    """An episode's score for rankings and intervals: its RMS error (rad), or :data:`DIVERGED_SCORE`."""
    return DIVERGED_SCORE if record.diverged else float(record.overall_rms_error)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % of all entries (25 % trimmed from each end).

    As ``scipy.stats.trim_mean(x, 0.25)``: floor(n / 4) entries are cut from each end.
    """
    x = np.sort(np.asarray(scores, dtype=float).ravel())
    if x.size == 0:
        raise ValueError("iqm needs at least one score")
    cut = x.size // 4
    return float(np.mean(x[cut : x.size - cut]))


def _score_matrix(scores: np.ndarray, reps: int, confidence: float) -> np.ndarray:
    """``scores`` as a float (runs, tasks) matrix, the bootstrap's settings checked."""
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {x.shape}")
    if not 0.0 < confidence < 1.0 or reps < 1:
        raise ValueError(f"need 0 < confidence < 1 and reps >= 1, got {confidence}, {reps}")
    return x


def _percentiles(values: Sequence[float], confidence: float) -> tuple[float, float]:
    """The equal-tailed percentile interval of bootstrap replicates."""
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(np.asarray(values, dtype=float), [tail, 100.0 - tail])
    return float(low), float(high)


def stratified_bootstrap_ci(
    scores: np.ndarray,
    rng: np.random.Generator,
    statistic: Callable[[np.ndarray], float] = iqm,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
) -> tuple[float, float]:
    """Percentile confidence interval of ``statistic`` by resampling runs within each task.

    Args:
        scores: Errors, shape (runs, tasks).
        rng: The generator the resampling draws from (pass a seeded one for reproducible reports).
        statistic: Maps a (runs, tasks) matrix to a number.
        reps: Bootstrap replicates (>= 1).
        confidence: In (0, 1).

    Returns:
        (low, high). With one run there is nothing to resample and the interval is the point.
    """
    x = _score_matrix(scores, reps, confidence)
    runs, tasks = x.shape
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    columns = np.arange(tasks)[None, None, :]
    return _percentiles([statistic(x[picks[k], columns[0]]) for k in range(reps)], confidence)


def episode_and_seed_bootstrap_ci(
    scores: np.ndarray,
    rng: np.random.Generator,
    statistic: Callable[[np.ndarray], float] = iqm,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
) -> tuple[float, float]:
    """Percentile confidence interval of ``statistic`` resampling the tasks, then the runs within each drawn task.

    :func:`stratified_bootstrap_ci` holds the tasks fixed: its interval is about these
    20 episodes. The held-out episodes are themselves draws from a scenario
    distribution, so this two-stage bootstrap also draws the tasks with replacement:
    its interval is about the distribution, and it is wider when episodes differ.

    Args:
        scores: Errors, shape (runs, tasks).
        rng: The generator the resampling draws from.
        statistic: Maps a (runs, tasks) matrix to a number.
        reps: Bootstrap replicates (>= 1).
        confidence: In (0, 1).

    Returns:
        (low, high).
    """
    x = _score_matrix(scores, reps, confidence)
    runs, tasks = x.shape
    columns = rng.integers(0, tasks, size=(reps, 1, tasks))
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    return _percentiles([statistic(x[picks[k], columns[k]]) for k in range(reps)], confidence)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X < Y) for errors (lower is better), averaged over tasks; ties count one half.

    Args:
        x: Errors of the candidate, shape (runs_x, tasks).
        y: Errors of the reference, shape (runs_y, tasks).
    """
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must be (runs, tasks) matrices over the same tasks, got {a.shape}, {b.shape}")
    less = (a[:, None, :] < b[None, :, :]).mean(axis=(0, 1))
    ties = (a[:, None, :] == b[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(less + 0.5 * ties))


def performance_profile(scores: np.ndarray, thresholds: Sequence[float] | np.ndarray) -> np.ndarray:
    """Fraction of all (run, task) errors at or below each threshold, shape (len(thresholds),)."""
    x = np.asarray(scores, dtype=float).ravel()
    return np.array([float(np.mean(x <= t)) for t in thresholds])
