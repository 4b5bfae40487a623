"""Fixed, physical observation scales for networks (``puma-train --obs-norm fixed``).

``VecNormalize``'s running statistics are fed by whatever the arm does in
training. A from-scratch learner's first episodes flail: the tracking error's
running std reaches 1-3 rad and its rate 7-30 rad/s, so a 1 mrad error reaches
the network as ~5e-4, below anything it can resolve. Fixed scales do not move:
each observation block is divided by the size a *tracking* arm gives it
(each part's ``scale`` in :data:`puma_envs.observation.BLOCKS`), then clipped to +-:data:`FIXED_CLIP`, so 1e-2 rad of
error is one unit from the first step to the last.

``--obs-blocks`` also chooses which blocks the network sees; the others reach
it as 0 (a linear policy's search then spends no exploration on, say, absolute
joint angles). The transform is the frozen
:class:`~baselines.learning.learned.ObservationNormalizer` with mean 0,
variance scale^2 and a ``keep`` mask, so evaluation applies exactly what
training did.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from puma_envs import observation

FIXED_CLIP = 10.0
"""Normalized inputs are clipped to +-this (VecNormalize's default): 0.1 rad of error is the most a
network sees, so a diverging arm cannot drive a linear policy's action without bound."""

EPSILON = 1e-8
"""Added to the variance, as VecNormalize does (it shifts the smallest scale, 1e-3, by 0.5 %)."""


def fixed_statistics(env: Any, blocks: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, variance and mask of the fixed scales for an env's observation.

    Args:
        env: A puma-envs env (any wrapper of one); its observation layout and action bound decide the sizes.
        blocks: The blocks the network sees (None: every block of the observation).

    Returns:
        ``(mean, var, keep)``, each of the observation's length: zeros, scale^2 and a bool mask.

    Raises:
        ValueError: If a block is not in the env's observation (the message names those it has).
    """
    base = env.unwrapped
    layout: Mapping[str, slice] = base.obs_slices
    chosen = tuple(layout) if blocks is None else tuple(blocks)
    unknown = [b for b in chosen if b not in layout]
    if unknown or not chosen:
        raise ValueError(f"observation blocks {list(unknown) or '(none)'}: choose from {list(layout)}")
    bound = np.asarray(base.action_space.high, dtype=np.float64)
    scale = observation.scales(layout, bound)
    keep = np.zeros(scale.shape, dtype=bool)
    for name in chosen:
        keep[layout[name]] = True
    return np.zeros(scale.shape), scale**2, keep


class FixedNormalize(VecNormalize):
    """``VecNormalize`` frozen at fixed scales, with the block mask applied after normalizing.

    Saved and loaded as ``VecNormalize`` is (``VecNormalize.load`` returns this class again);
    it never updates its statistics and never normalizes rewards.

    Args:
        venv: The vectorized training env.
        mean: Observation mean (zeros for :func:`fixed_statistics`).
        var: Observation variance (scale^2).
        keep: Entries the network sees; the others are set to 0.
    """

    def __init__(self, venv: VecEnv, mean: np.ndarray, var: np.ndarray, keep: np.ndarray) -> None:
        super().__init__(venv, training=False, norm_obs=True, norm_reward=False, clip_obs=FIXED_CLIP, epsilon=EPSILON)
        rms: Any = self.obs_rms
        rms.mean, rms.var = np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64)
        self.keep = np.array(keep, dtype=bool)

    def _normalize_obs(self, obs: np.ndarray, obs_rms: Any) -> np.ndarray:
        return np.where(self.keep, super()._normalize_obs(obs, obs_rms), 0.0)


def fixed_normalize(venv: VecEnv, stack: Any, blocks: Sequence[str] | None = None) -> FixedNormalize:
    """``venv`` behind :class:`FixedNormalize` at the fixed scales of ``stack``'s env (a
    :class:`~baselines.learning.stack.PolicyStack`), showing the network ``blocks`` (None: all)."""
    probe = stack.make_env()
    try:
        return FixedNormalize(venv, *fixed_statistics(probe, blocks))
    finally:
        probe.close()
