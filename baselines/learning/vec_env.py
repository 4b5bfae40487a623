"""SB3's ``VecEnv`` over the native vector env, so SB3 trains on N arms stepped as one batch.

SB3 consumes its own ``VecEnv`` API, not Gymnasium's ``VectorEnv``: autoreset in
the same step (the returned observation of a finished arm is already its next
episode's first, the last one is in ``info["terminal_observation"]``), infos as
a list of dicts, ``seed()`` before ``reset()``. :class:`NativeVecEnv` gives
exactly what ``DummyVecEnv`` of the same single envs gives, bit for bit in
observations, rewards and dones (``tests/test_native_training.py`` trains PPO
both ways and compares the weights).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from baselines.learning.stack import centered_offset
from controllers.residual import to_raw_action
from puma_envs.difficulty import at_difficulty, check_difficulty
from puma_envs.vector import PumaTrackingVectorEnv


def unbatch_infos(infos: dict[str, Any], n: int, keys: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Gymnasium's batched info (arrays with ``_key`` masks) as one dict per sub-env, as a single env gives it.

    Args:
        infos: A vector env's info.
        n: Number of sub-envs.
        keys: Top-level keys to keep (None: all).
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key in infos if keys is None else keys:
        if key.startswith("_") or key not in infos:
            continue
        value, mask = infos[key], infos[f"_{key}"]
        if isinstance(value, dict):
            for i, nested in enumerate(unbatch_infos(value, n)):
                if mask[i]:
                    out[i][key] = nested
        else:
            for i in np.flatnonzero(mask).tolist():
                out[i][key] = value[i]
    return out


class NativeVecEnv(VecEnv):
    """A :class:`~puma_envs.vector.PumaTrackingVectorEnv` as SB3's ``VecEnv``, with ``DummyVecEnv``'s semantics.

    Args:
        vector: The native vector env (its arms are the sub-envs).
        action_map: (offset, scale): a network action a in [-1, 1]^6 is applied
            as offset + scale * a (what ``PolicyStack``'s action wrapper does per
            env); None passes actions through.
        info_keys: The info keys each step's per-env dicts carry (None: all of
            them, as ``DummyVecEnv``). Building per-env dicts costs about a
            microsecond per key and arm; training needs only what its monitor logs.
        center: Where each observation holds the centre a network action is offset by
            (``PolicyStack.center``), or None.
    """

    def __init__(
        self,
        vector: PumaTrackingVectorEnv,
        action_map: tuple[np.ndarray, np.ndarray] | None = None,
        info_keys: Sequence[str] | None = None,
        center: slice | None = None,
    ) -> None:
        self.vector = vector
        self._map = action_map
        self._center = center
        self._last_obs: np.ndarray | None = None
        self._info_keys = None if info_keys is None else tuple(info_keys)
        action_space: gym.spaces.Space[Any] = vector.single_action_space
        if action_map is not None:
            action_space = gym.spaces.Box(-1.0, 1.0, action_map[0].shape, dtype=np.float32)
        self._actions: np.ndarray | None = None
        # The arms' scenario as built, and the difficulty their next episodes are drawn at (None: as built).
        self._base = vector.envs[0].scenario
        self._difficulty: float | None = None
        super().__init__(vector.num_envs, vector.single_observation_space, action_space)

    def set_difficulty(self, difficulty: float) -> None:
        """Draw every arm's episodes from the next reset on at ``difficulty`` in [0, 1]
        (:class:`~puma_envs.difficulty.Difficulty`'s rule, for the batch)."""
        self._difficulty = check_difficulty(difficulty)

    def _episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        if self._difficulty is None:
            return options
        return {**options, "scenario": at_difficulty(self._base, self._difficulty)}

    # -- the VecEnv protocol ------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        """Reset every arm with the seeds and options given since the last reset (then forgotten)."""
        options = self._options[0]
        if any(o != options for o in self._options):
            raise ValueError("NativeVecEnv resets every arm with the same options; got different ones per env")
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, infos = self.vector.reset(seed=seeds, options=self._episode_options(options) or None)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        self._last_obs = obs
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        if self._map is None:
            actions = self._actions
        else:
            offset, scale = self._map
            actions = to_raw_action(self._actions, centered_offset(offset, self._center, self._last_obs), scale)
        self._actions = None
        obs, rewards, terminated, truncated, infos = self.vector.step(actions)
        dones = terminated | truncated
        step_infos = unbatch_infos(infos, self.num_envs, self._info_keys)
        for i, info in enumerate(step_infos):
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if dones.any():
            # SB3's autoreset is same-step: the finished arms start over now.
            for i in np.flatnonzero(dones).tolist():
                step_infos[i]["terminal_observation"] = obs[i].copy()
            fresh, reset_infos = self.vector.reset(options=self._episode_options({"reset_mask": dones}))
            obs[dones] = fresh[dones]
            for i, info in enumerate(unbatch_infos(reset_infos, self.num_envs)):
                if dones[i]:
                    self.reset_infos[i] = info
        self._last_obs = obs
        # DummyVecEnv's buffers: float32 rewards, bool dones.
        return obs, rewards.astype(np.float32), dones, step_infos

    def close(self) -> None:
        self.vector.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.vector.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":  # the vector renders; its arms never do
            return [self.vector.render_mode for _ in self._get_indices(indices)]
        return [getattr(self.vector.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"NativeVecEnv cannot set {attr_name!r} on its arms: they share one batch; build a new vector env instead"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        if method_name == "set_difficulty" and indices is None:
            # The one arm method a batch can honour: it changes what the next episodes draw, for every arm.
            self.set_difficulty(*method_args, **method_kwargs)
            return [None] * self.num_envs
        raise AttributeError(
            f"NativeVecEnv cannot call {method_name!r} on its arms: the batch holds their step state, and a call"
            " on one arm's env (a reset, an inner loop) would take it out of the batch; use DummyVecEnv"
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
