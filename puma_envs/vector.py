"""A native vector env: N arms in one process, every step's arithmetic on (N, 6) arrays.

``gym.make_vec(env_id, num_envs=N)`` builds it for every registered id (their
``vector_entry_point``). Arm i is, bit for bit, the single env
:class:`~puma_envs.env.PumaTrackingEnv` that ``SyncVectorEnv`` would run as its
sub-env i: the same episodes, observations, rewards, terminations and infos,
in Gymnasium's info layout. What differs is the cost: actuation, disturbances,
measurement, cost terms, observations and infos run once per step on (N, ...)
arrays instead of once per arm, and only PyBullet and pinocchio are called per
arm (:class:`~puma_envs.plant.PlantBatch`).

Each arm keeps a full single env for everything outside the step (episode
sampling, payloads, rendering): ``reset`` is the single env's own reset, and the
vector env then takes over that env's episode tables and plant.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from puma_envs.config import REWARD_TERMS, ConfiguredEnv
from puma_envs.constants import N_JOINTS
from puma_envs.env import PumaTrackingEnv, real_array
from puma_envs.period import Arms, Held, Period
from puma_envs.plant import PlantBatch
from puma_envs.render import Scene
from puma_envs.stages import PERIOD_KEYS, divergence_reason

VECTOR_RENDER_MODES = (None, "rgb_array")
"""Render modes of the vector env (a GUI window per arm is not offered)."""

MAX_NUM_ENVS = 1024
"""Most arms one vector env runs (each holds a PyBullet client)."""


class PumaTrackingVectorEnv(ConfiguredEnv, VectorEnv, EzPickle):
    """``num_envs`` PUMA 560 tracking envs stepped as one batch; Gymnasium's next-step autoreset.

    Args:
        num_envs: Number of arms, 1 to :data:`MAX_NUM_ENVS`.
        **env_kwargs: The arguments of :class:`~puma_envs.env.PumaTrackingEnv`,
            shared by every arm; ``render_mode`` is one of :data:`VECTOR_RENDER_MODES`.

    Behaviour a user of Gymnasium's vector API can rely on:

    - ``reset(seed=s)`` seeds arm i with ``s + i`` (a list gives each arm its own
      seed, None draws fresh ones), as ``SyncVectorEnv`` does; ``options`` go to
      every arm, and ``options["reset_mask"]`` (bool, shape (N,)) resets only the
      arms it marks.
    - Autoreset is next-step (``metadata["autoreset_mode"]``): after an arm's
      episode ends, its next ``step`` ignores that arm's action and returns its
      reset observation, reward 0, not terminated, not truncated and the reset info.
    - ``info`` is what ``SyncVectorEnv`` builds from the single envs' infos: each
      key an array over arms with a ``_key`` mask of the arms that have it. With
      ``action_repeat > 1``, ``info["trace"]`` arrays have shape (N, P, ...), P
      the periods the longest-running arm ran this step; an arm that ended
      earlier has zeros after its last period (``SyncVectorEnv`` cannot batch
      traces of different lengths at all).
    - Inner loops (a residual policy's classical law) are single-env only: an
      arm given one is refused at reset.

    Attributes:
        envs: The arms' single envs. They sample and lay out each episode and
            own the plants; read their configuration from them (``scenario``,
            ``nominal_model``, spaces), not their step state (``time``, the
            plant's joint state), which the batch advances instead.
    """

    metadata = {  # noqa: RUF012 (VectorEnv's own attribute)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": ["rgb_array"],
        "render_fps": PumaTrackingEnv.metadata["render_fps"],
    }

    def __init__(self, num_envs: int = 1, **env_kwargs: Any) -> None:
        EzPickle.__init__(self, num_envs=num_envs, **env_kwargs)
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or not (1 <= num_envs <= MAX_NUM_ENVS)
        ):
            raise ValueError(f"num_envs must be an integer in [1, {MAX_NUM_ENVS}], got {num_envs!r}")
        render_mode = env_kwargs.get("render_mode")
        if render_mode not in VECTOR_RENDER_MODES:
            raise ValueError(f"render_mode of a vector env must be one of {VECTOR_RENDER_MODES}, got {render_mode!r}")
        # The arms render through scenes of their own (see render), never through their envs.
        arm_kwargs = {**env_kwargs, "render_mode": None}
        self.envs: list[PumaTrackingEnv] = []
        try:
            for _ in range(int(num_envs)):
                self.envs.append(PumaTrackingEnv(**arm_kwargs))
        except BaseException:
            for env in self.envs:
                env.close()
            raise
        first = self.envs[0]
        # Every arm was built from the same arguments, so from one config: the batch shares it.
        config = self.config = first.config
        n = self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.single_action_space = first.action_space
        self.single_observation_space = first.observation_space
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._plants = PlantBatch([env.plant for env in self.envs])
        # The batch's episode state, row i for arm i, and its control period (puma_envs.period).
        self._arms = Arms(config, first.actuator, self._plants, cast(spaces.Box, first.observation_space))
        self._scenes: list[Scene | None] = [None] * n
        self._arange = np.arange(n)
        self._observation_rows = np.zeros((n, max(where.stop for where in config.obs_slices.values())))
        self._every_arm = np.ones(n, dtype=bool)  # copied into every info key's mask
        self._autoreset = np.zeros(n, dtype=bool)
        self._started = False

    # -- episodes ---------------------------------------------------------------------
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every arm (or those in ``options["reset_mask"]``); see the class doc for seeding.

        Returns:
            Observations, shape (N, obs_dim), and the batched reset infos.
        """
        seeds = self._seeds(seed)
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        if not self._started and not mask.all():
            raise RuntimeError("the first reset must reset every arm (no reset_mask)")
        infos: dict[str, Any] = {}
        for arm in np.flatnonzero(mask):
            infos = self._add_info(infos, self._reset_arm(int(arm), seeds[arm], options), int(arm))
            self._autoreset[arm] = False  # arm by arm: a failure part-way leaves the others' flags right
        self._started = True
        return self._observation_rows.copy(), infos

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        if (
            isinstance(seed, Sequence)
            and not isinstance(seed, (str, bytes))
            and len(seed) == self.num_envs
            and all(s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool)) for s in seed)
        ):
            return [None if s is None else int(s) for s in seed]
        raise ValueError(
            f"seed must be None, an integer (arm i gets seed + i) or {self.num_envs} integers or None, got {seed!r}"
        )

    def _reset_mask(self, mask: Any) -> np.ndarray:
        if mask is None:
            return np.ones(self.num_envs, dtype=bool)
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},)")
        if not mask.any():
            raise ValueError("options['reset_mask'] must mark at least one arm")
        return mask

    def _reset_arm(self, arm: int, seed: int | None, options: dict[str, Any]) -> dict[str, Any]:
        """Arm ``arm``'s single env resets itself; the batch takes over its episode. Returns the reset info."""
        env = self.envs[arm]
        if env.inner_loop is not None:
            raise ValueError(
                f"arm {arm} has an inner loop (set_inner_loop): the vector env runs bare arms only;"
                " run residual policies on single envs"
            )
        obs, info = env.reset(seed=seed, options=options or None)
        self._plants.refresh(arm)
        self._arms.adopt(arm, env.tables, env.nominal_model, env.plant.state_vector())
        self._observation_rows[arm] = obs
        return info

    # -- the step ---------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One policy step of every arm: arm i does what its single env's ``step(actions[i])`` would.

        Args:
            actions: Shape (N, 6), finite, in the single env's action units.

        Returns:
            Observations (N, obs_dim), rewards (N,), terminated (N,), truncated (N,)
            and the batched info (see the class doc).

        Raises:
            ValueError: If the actions have the wrong shape or are not finite.
            RuntimeError: If called before ``reset``.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        actions = self._checked_actions(actions, ~self._autoreset)
        n = self.num_envs
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        resetting = self._autoreset
        if resetting.any():
            reset_infos: dict[str, Any] = {}
            for arm in np.flatnonzero(resetting):
                reset_infos = self._add_info(reset_infos, self._reset_arm(int(arm), None, {}), int(arm))
            arms = np.flatnonzero(~resetting)
            infos = self._step_arms(arms, actions[arms], rewards, terminated, truncated) if arms.size else {}
            # Disjoint arms and disjoint keys (reset infos are episode metadata): one dict holds both.
            infos.update(reset_infos)
        else:
            infos = self._step_arms(self._arange, actions, rewards, terminated, truncated)
        self._autoreset = terminated | truncated
        return self._observation_rows.copy(), rewards, terminated, truncated, infos

    def _checked_actions(self, actions: Any, stepping: np.ndarray) -> np.ndarray:
        """The actions as float64 (N, 6), or a ValueError saying what is wrong with them.

        Only the arms that step must have finite actions: a resetting arm's is ignored, as in ``SyncVectorEnv``.
        """
        checked = real_array(actions, (self.num_envs, N_JOINTS), "actions")
        finite = np.isfinite(checked).all(axis=1)
        if not finite[stepping].all():
            bad = np.flatnonzero(stepping & ~finite).tolist()
            raise ValueError(f"actions must be finite; arm(s) {bad} are not")
        return checked

    def _step_arms(
        self,
        arms: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> dict[str, Any]:
        """Hold ``actions`` (row r for arm ``arms[r]``) for up to ``action_repeat`` periods; returns the infos.

        ``arms`` lists every arm on all but the steps where some arm resets;
        then the batch's arrays are used whole (views, not gathers).
        """
        every = arms.size == self.num_envs
        select: slice | np.ndarray = slice(None) if every else arms
        held = self._arms.hold(actions, arms)
        rewards[select] = held.reward
        terminated[select] = held.diverged
        truncated[select] = held.truncated
        self._observation_rows[select] = self._arms.observe(select, held=held)
        return self._step_infos(arms, every, held)

    def _step_infos(self, arms: np.ndarray, every: bool, held: Held) -> dict[str, Any]:
        """The step's infos in ``SyncVectorEnv``'s layout (zeros and a False mask for arms not stepped).

        Every key gets a mask array of its own, as ``SyncVectorEnv`` gives: code that merges infos writes to them.
        """
        n = self.num_envs
        if every:
            mask = self._every_arm
        else:
            mask = np.zeros(n, dtype=bool)
            mask[arms] = True

        def spread(values: np.ndarray) -> np.ndarray:
            if every:
                return values
            out = np.zeros((n, *values.shape[1:]), dtype=values.dtype)
            out[arms] = values
            return out

        infos: dict[str, Any] = {}
        for key, values in _last_period(held.periods, arms.size).items():
            infos[key] = spread(values)
            infos[f"_{key}"] = mask.copy()
        rewards = spread(held.terms)
        returns = spread(self._arms.returns[arms])
        nested: dict[str, Any] = {}
        for index, name in enumerate(REWARD_TERMS):
            nested[name] = infos[f"reward_{name}"] = rewards[:, index]
            infos[f"return_{name}"] = returns[:, index]
            nested[f"_{name}"] = mask.copy()
            infos[f"_reward_{name}"] = mask.copy()
            infos[f"_return_{name}"] = mask.copy()
        infos["reward_terms"] = nested
        infos["_reward_terms"] = mask.copy()
        if self.action_repeat > 1:
            infos["trace"] = self._trace_infos(arms, held.periods, mask)
            infos["_trace"] = mask.copy()
        diverged = held.diverged
        if diverged.any():
            reasons = np.full(n, None, dtype=object)
            reason_mask = np.zeros(n, dtype=bool)
            for arm in arms[diverged]:
                reasons[arm] = divergence_reason(
                    self._arms.state[arm], infos["error"][arm], self.config.terminate_error
                )
                reason_mask[arm] = True
            infos["termination_reason"], infos["_termination_reason"] = reasons, reason_mask
        return infos

    def _trace_infos(
        self, arms: np.ndarray, periods: list[tuple[np.ndarray, Period]], mask: np.ndarray
    ) -> dict[str, Any]:
        """``info["trace"]``: per key (N, periods, ...), zero past an arm's last period."""
        out: dict[str, Any] = {}
        for field, key in enumerate(PERIOD_KEYS):
            sample = periods[0][1][field]
            table = np.zeros((self.num_envs, len(periods), *sample.shape[1:]), dtype=sample.dtype)
            for index, (rows, period) in enumerate(periods):
                table[arms[rows], index] = period[field]
            out[key] = table
            out[f"_{key}"] = mask.copy()
        return out

    # -- rendering and teardown ----------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per arm (see ``PumaTrackingEnv.render``), or None without a render mode."""
        if self.render_mode is None:
            return None
        frames = []
        for arm in range(self.num_envs):
            scene = self._scenes[arm]
            if scene is None:
                scene = self._scenes[arm] = Scene(ghost=self.render_ghost)
            k = int(self._arms.k[arm])
            q_ref = self._arms.table[arm, k, :N_JOINTS] if self._started and self.render_ghost else None
            scene.pose(self._arms.state[arm, :N_JOINTS], q_ref)
            frames.append(scene.rgb())
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Shut every arm's physics server and render scene down."""
        for env in self.envs:
            env.close()
        for scene in self._scenes:
            if scene is not None:
                scene.close()
        self._scenes = [None] * self.num_envs


def _last_period(periods: list[tuple[np.ndarray, Period]], n: int) -> dict[str, np.ndarray]:
    """Each stepped arm's last period, per info key, shape (n, ...): arms stop at different periods."""
    if len(periods) == 1:
        return dict(zip(PERIOD_KEYS, periods[0][1], strict=False))
    last: dict[str, np.ndarray] = {}
    for rows, period in periods:
        for key, values in zip(PERIOD_KEYS, period, strict=False):
            if key not in last:
                last[key] = np.zeros((n, *values.shape[1:]), dtype=values.dtype)
            last[key][rows] = values
    return last
