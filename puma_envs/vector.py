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
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from puma_envs import stages
from puma_envs.actuation import actuate, clip
from puma_envs.config import REWARD_TERMS, ConfiguredEnv
from puma_envs.constants import N_JOINTS
from puma_envs.env import PumaTrackingEnv, real_array
from puma_envs.plant import PlantBatch
from puma_envs.render import Scene
from puma_envs.stages import PERIOD_KEYS, divergence_reason, due_payloads

VECTOR_RENDER_MODES = (None, "rgb_array")
"""Render modes of the vector env (a GUI window per arm is not offered)."""

MAX_NUM_ENVS = 1024
"""Most arms one vector env runs (each holds a PyBullet client)."""

_TRACKING, _VELOCITY, _EFFORT, _DIVERGENCE = range(len(REWARD_TERMS))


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
        self._actuator = first.actuator
        self._integrate = "error_integral" in config.observation_extras
        self._remember_action = "previous_action" in config.observation_extras
        self._velocity_charged = config.reward_weights["velocity"] != 0.0
        box = config.observation_space()
        self._obs_low, self._obs_high = box.low, box.high
        self._plants = PlantBatch([env.plant for env in self.envs])
        self._scenes: list[Scene | None] = [None] * n
        self._arange = np.arange(n)
        # The batch's episode state, row i for arm i; the tables are laid out by _adopt_episode.
        self._k = np.zeros(n, dtype=np.int64)
        self._n_steps = np.zeros(n, dtype=np.int64)
        self._velocity_bound = np.zeros(n)
        self._has_input = np.zeros(n, dtype=bool)
        self._has_output = np.zeros(n, dtype=bool)
        self._has_measurement_offset = np.zeros(n, dtype=bool)
        # One wide table per arm, row k holding everything period k reads after its step:
        # the reference row of the observation, then the input torque of period k-1 (so
        # one gather serves a whole period), the output offset and the measurement offset.
        self._ref_width = config.obs_slices["time"].stop - 2 * N_JOINTS
        self._input_at = slice(self._ref_width, self._ref_width + N_JOINTS)
        self._output_at = slice(self._ref_width + N_JOINTS, self._ref_width + 2 * N_JOINTS)
        self._offset_at = slice(self._ref_width + 2 * N_JOINTS, self._ref_width + 4 * N_JOINTS)
        self._table = np.zeros((n, 1, self._offset_at.stop))
        self._events: list[list[tuple[int, float, float]]] = [[] for _ in range(n)]
        self._next_event = np.full(n, -1, dtype=np.int64)
        self._nominal = [env.nominal_model for env in self.envs]
        self._state = np.zeros((n, 2 * N_JOINTS))
        self._measurement = np.zeros((n, 2 * N_JOINTS))
        self._error_integral = np.zeros((n, N_JOINTS))
        self._previous_action = np.zeros((n, N_JOINTS))
        self._returns = np.zeros((n, len(REWARD_TERMS)))
        self._observation_rows = np.zeros((n, self._obs_low.shape[0]))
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
        self._adopt_episode(arm, env)
        self._observation_rows[arm] = obs
        return info

    def _adopt_episode(self, arm: int, env: PumaTrackingEnv) -> None:
        """Copy the tables ``env.reset`` laid out into row ``arm`` of the batch's tables."""
        tables = env.tables
        length = tables.ref_rows.shape[0]  # n_steps + 1: periods 0..n_steps
        if length > self._table.shape[1]:
            # The table only ever grows: an episode longer than any before.
            grown = np.zeros((self.num_envs, length, self._table.shape[2]))
            grown[:, : self._table.shape[1]] = self._table
            self._table = grown
        table = self._table[arm]
        table[:] = 0.0
        table[:length, : self._ref_width] = tables.ref_rows
        table[1:length, self._input_at] = tables.input_torque[: length - 1]
        table[:length, self._output_at] = tables.output_offset[:length]
        table[:length, self._offset_at] = tables.measurement_offset[:length]
        self._k[arm] = 0
        self._n_steps[arm] = tables.n_steps
        self._velocity_bound[arm] = tables.velocity_bound
        self._has_input[arm] = tables.has_input
        self._has_output[arm] = tables.has_output
        self._has_measurement_offset[arm] = tables.has_measurement_offset
        self._events[arm] = list(tables.payload_events)
        self._next_event[arm] = self._events[arm][0][0] if self._events[arm] else -1
        self._nominal[arm] = env.nominal_model
        self._state[arm] = env.plant.state_vector()
        self._measurement[arm] = env.measurement
        self._error_integral[arm] = 0.0
        self._previous_action[arm] = 0.0
        self._returns[arm] = 0.0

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
        n = arms.size
        terms = np.zeros((n, len(REWARD_TERMS)))
        diverged = np.zeros(n, dtype=bool)
        trace: dict[str, list[tuple[np.ndarray, np.ndarray]]] | None = None
        if self.action_repeat == 1:
            last = self._period(select, arms, actions)
            self._charge(terms, slice(None), last)
            self._integrate_error(select, arms, last)
            diverged = last["diverged"]
        else:
            # Arms end at different periods: each period runs the arms still going.
            last, trace = {}, {key: [] for key in PERIOD_KEYS}
            rows = np.arange(n)
            for _ in range(self.action_repeat):
                going = arms[rows]
                period = self._period(slice(None) if rows.size == self.num_envs else going, going, actions[rows])
                self._charge(terms, rows, period)
                self._integrate_error(going, going, period)
                diverged[rows] = period["diverged"]
                for key in PERIOD_KEYS:
                    trace[key].append((rows, period[key]))
                    if key not in last:
                        last[key] = np.zeros((n, *period[key].shape[1:]), dtype=period[key].dtype)
                    last[key][rows] = period[key]
                # An episode that ends inside a policy period makes its last step shorter.
                running = ~period["diverged"] & (period["k"] < self._n_steps[going])
                if not running.any():
                    break
                rows = rows[running]
        if self._remember_action:
            self._previous_action[select] = clip(self._actuator, actions)[0]
        k = self._k[select]
        self._returns[select] += terms
        rewards[select] = stages.total_reward(
            terms[:, _TRACKING], terms[:, _VELOCITY], terms[:, _EFFORT], terms[:, _DIVERGENCE]
        )
        terminated[select] = diverged
        truncated[select] = (k >= self._n_steps[select]) & ~diverged
        # One period: its gathered rows are the observation's; otherwise arms stopped at different periods.
        rows = last["row"][:, : self._ref_width] if trace is None else self._table[arms, k, : self._ref_width]
        obs = self._observe(select, rows, diverged)
        self._observation_rows[select] = obs
        return self._step_infos(arms, every, last, terms, trace, diverged)

    def _period(self, select: slice | np.ndarray, arms: np.ndarray, actions: np.ndarray) -> dict[str, Any]:
        """One control period of ``arms``: actuate -> disturb -> simulate -> measure.

        ``select`` indexes the batch's arrays for these arms (a slice when they are all the arms).
        """
        k = self._k[select]
        measurement = self._measurement[select]
        actuation = actuate(
            self._actuator,
            actions,
            measurement[:, :N_JOINTS],
            measurement[:, N_JOINTS:],
            [self._nominal[arm] for arm in arms] if self._actuator.linearize else (),
        )
        tau = actuation.torque
        # Everything this period reads from the episode tables, in one gather.
        row = self._table[arms, k + 1]
        disturbance = row[:, self._input_at]
        applied = stages.with_offset(tau, disturbance, self._has_input[select])
        state = self._state[select]
        due = np.flatnonzero(k == self._next_event[select])  # -1: no event left, never a period
        if due.size:
            state = state.copy()
            for r in due:
                state[r] = self._pick_up(int(arms[r]), state[r])
        state = self._plants.step(arms, state, applied)
        k = k + 1
        self._k[select] = k
        self._state[select] = state
        q = state[:, :N_JOINTS]
        y = stages.with_offset(q, row[:, self._output_at], self._has_output[select])
        measurement = stages.with_offset(state, row[:, self._offset_at], self._has_measurement_offset[select])
        self._measurement[select] = measurement
        ref_q = row[:, :N_JOINTS]
        error = y - ref_q
        within = stages.healthy(self.config, state, error)
        any_diverged = not within.all()
        return {
            "error": error,
            "true_error": q - ref_q,
            "torque": tau,
            "disturbance_torque": disturbance,
            "clipped": actuation.clipped,
            "saturated": actuation.saturated,
            "time": k * self.config.control_dt,
            "diverged": ~within,
            "any_diverged": any_diverged,
            "k": k,
            "row": row,
            "state": state,
            "measurement": measurement,
            "select": select,
            "arms": arms,
        }

    def _pick_up(self, arm: int, state: np.ndarray) -> np.ndarray:
        """Arm ``arm`` picks up the payloads due now; returns its true state after the reload."""
        due, self._next_event[arm] = due_payloads(self._events[arm], int(self._k[arm]))
        for mass, offset in due:
            state = self._plants.pick_up(arm, state, mass, offset)
        return state

    def _charge(self, terms: np.ndarray, rows: slice | np.ndarray, period: dict[str, Any]) -> None:
        """Add one period's costs (:mod:`puma_envs.stages`, as the single env does) to ``terms[rows]``."""
        diverged, any_diverged = period["diverged"], period["any_diverged"]
        select = period["select"]
        velocity_bound = self._velocity_bound[select]
        velocity_error = (
            period["state"][:, N_JOINTS:] - period["row"][:, N_JOINTS : 2 * N_JOINTS]
            if self._velocity_charged
            else None
        )
        tracking, velocity, effort = stages.period_costs(
            self.config, period["error"], velocity_error, period["torque"], velocity_bound
        )
        charged = [(_TRACKING, tracking), (_EFFORT, effort)]
        if velocity_error is not None:
            charged.insert(1, (_VELOCITY, velocity))
        for term, cost in charged:
            # A diverged period charges only the divergence term (x - 0.0 is x, bit for bit).
            terms[rows, term] -= np.where(diverged, 0.0, cost) if any_diverged else cost
        if any_diverged:
            hit = np.flatnonzero(diverged)
            arms, k = period["arms"][hit], period["k"][hit]
            left = (self._n_steps[arms] - k).astype(np.float64)
            rows_hit = hit if isinstance(rows, slice) else rows[hit]
            terms[rows_hit, _DIVERGENCE] -= stages.divergence_cost(self.config, self._velocity_bound[arms], left)

    def _integrate_error(self, select: slice | np.ndarray, arms: np.ndarray, period: dict[str, Any]) -> None:
        """Advance the ``error_integral`` block of the arms that did not diverge (when it is observed)."""
        if not self._integrate:
            return
        integral = stages.integrated_error(
            self.config,
            self._error_integral[select],
            period["measurement"][:, :N_JOINTS],
            period["row"][:, :N_JOINTS],
        )
        keep = period["diverged"]
        if period["any_diverged"]:
            integral[keep] = self._error_integral[select][keep]
        self._error_integral[select] = integral

    def _observe(self, select: slice | np.ndarray, rows: np.ndarray, diverged: np.ndarray) -> np.ndarray:
        """Observations of the ``select``ed arms from their reference rows; a diverged arm's finite and in bounds."""
        obs = stages.observation(
            self.config, self._measurement[select], rows, self._error_integral[select], self._previous_action[select]
        )
        if diverged.any():
            hit = np.flatnonzero(diverged)
            obs[hit] = stages.safe_observation(self._obs_low, self._obs_high, obs[hit])
        return obs

    def _step_infos(
        self,
        arms: np.ndarray,
        every: bool,
        last: dict[str, Any],
        terms: np.ndarray,
        trace: dict[str, list[tuple[np.ndarray, np.ndarray]]] | None,
        diverged: np.ndarray,
    ) -> dict[str, Any]:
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
        for key in PERIOD_KEYS:
            infos[key] = spread(last[key])
            infos[f"_{key}"] = mask.copy()
        rewards = spread(terms)
        returns = spread(self._returns[arms])
        nested: dict[str, Any] = {}
        for index, name in enumerate(REWARD_TERMS):
            nested[name] = infos[f"reward_{name}"] = rewards[:, index]
            infos[f"return_{name}"] = returns[:, index]
            nested[f"_{name}"] = mask.copy()
            infos[f"_reward_{name}"] = mask.copy()
            infos[f"_return_{name}"] = mask.copy()
        infos["reward_terms"] = nested
        infos["_reward_terms"] = mask.copy()
        if trace is not None:
            infos["trace"] = self._trace_infos(arms, trace, mask)
            infos["_trace"] = mask.copy()
        if diverged.any():
            reasons = np.full(n, None, dtype=object)
            reason_mask = np.zeros(n, dtype=bool)
            for arm in arms[diverged]:
                reasons[arm] = divergence_reason(self._state[arm], infos["error"][arm], self.config.terminate_error)
                reason_mask[arm] = True
            infos["termination_reason"], infos["_termination_reason"] = reasons, reason_mask
        return infos

    def _trace_infos(
        self, arms: np.ndarray, trace: dict[str, list[tuple[np.ndarray, np.ndarray]]], mask: np.ndarray
    ) -> dict[str, Any]:
        """``info["trace"]``: per key (N, periods, ...), zero past an arm's last period."""
        out: dict[str, Any] = {}
        for key, periods in trace.items():
            sample = periods[0][1]
            table = np.zeros((self.num_envs, len(periods), *sample.shape[1:]), dtype=sample.dtype)
            for index, (rows, values) in enumerate(periods):
                table[arms[rows], index] = values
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
            k = int(self._k[arm])
            q_ref = self._table[arm, k, :N_JOINTS] if self._started and self.render_ghost else None
            scene.pose(self._state[arm, :N_JOINTS], q_ref)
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
