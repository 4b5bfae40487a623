"""The control period's sequence, written once for one arm and for a batch of arms: :class:`Arms`.

Every control period: command -> actuate (clip, linearize, saturate) -> disturb
and simulate (payload events first) -> measure -> cost -> the period's infos ->
divergence. A policy action is held for ``action_repeat`` periods
(:meth:`Arms.hold`); an arm whose episode ends inside them stops there.

The single env (:class:`~puma_envs.env.PumaTrackingEnv`) holds ``Arms`` of one
arm over its :class:`~puma_envs.plant.BulletPlant`; the native vector env
(:class:`~puma_envs.vector.PumaTrackingVectorEnv`) holds ``Arms`` of N over a
:class:`~puma_envs.plant.PlantBatch`. Row i of the batch gets the bits arm i
gets alone: the arithmetic is :mod:`puma_envs.stages`', element by element.
Where numpy's small-array overhead would cost one arm more than the arithmetic,
the one-arm path keeps Python scalars (a step's index, flags, the four reward
terms) and rebinds arrays where the batch writes rows; the operations and their
order are the same.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from puma_envs import stages
from puma_envs.actuation import Actuation, Actuator, clip, drive, record
from puma_envs.config import REWARD_TERMS, EnvConfig
from puma_envs.constants import N_JOINTS
from puma_envs.model import RigidBodyModel
from puma_envs.observation import assemble
from puma_envs.plant import BulletPlant, PlantBatch
from puma_envs.stages import due_payloads
from puma_envs.tables import EpisodeTables, row_layout

TRACKING, VELOCITY, EFFORT, DIVERGENCE = range(len(REWARD_TERMS))
"""Indices of :data:`~puma_envs.config.REWARD_TERMS` in a batch's terms."""

_N_TERMS = len(REWARD_TERMS)


class Period(NamedTuple):
    """What one control period did, for one arm ((6,) arrays) or a batch's stepped rows ((n, 6)).

    The first fields are :data:`~puma_envs.stages.PERIOD_KEYS`, the period's infos.
    """

    error: np.ndarray
    true_error: np.ndarray
    torque: np.ndarray
    disturbance_torque: np.ndarray
    clipped: np.ndarray
    saturated: np.ndarray
    time: Any
    diverged: Any
    k: Any
    row: np.ndarray
    """The episode tables' row this period read, (width,) or (n, width): after it, the observation's reference."""


class Held(NamedTuple):
    """One policy action held: its reward terms, periods and ending, for one arm or the stepped rows.

    Attributes:
        terms: The step's reward terms: one arm's by name (:data:`~puma_envs.config.REWARD_TERMS`), a batch's
            (n, 4) in that order.
        reward: Their sum (:func:`~puma_envs.stages.total_reward`).
        periods: Each period run, with the rows of the stepped arms it ran (None for one arm).
        diverged: Whether each arm's episode ended by divergence.
        truncated: Whether each arm's episode reached its end without diverging.
    """

    terms: Any
    reward: Any
    periods: list[tuple[Any, Period]]
    diverged: Any
    truncated: Any


class Rows(NamedTuple):
    """The batch's arms a period runs: rows of the step's arrays, the arms, and the index of the batch's arrays."""

    stepping: np.ndarray | slice
    going: np.ndarray
    select: np.ndarray | slice


def _rows(arms: np.ndarray, stepping: np.ndarray | slice, n: int) -> Rows:
    """The :class:`Rows` of ``arms[stepping]``; slices (views, not gathers) where they are every row or arm."""
    going = arms if isinstance(stepping, slice) else arms[stepping]
    return record(Rows, (stepping, going, slice(None) if going.size == n else going))


class Arms:
    """The episode state of one arm or of a batch, and the control period that advances it.

    Args:
        config: The env's configuration, shared by every arm.
        actuator: Clip, linearize and saturate (:class:`~puma_envs.actuation.Actuator`).
        plant: One arm's plant, or a batch's.
        observation_space: One arm's observation box, into which a diverged arm's observation is put.
    """

    # One arm: Python scalars and (6,) or (12,) arrays; a batch: the same as (n,) and (n, 6) arrays, row i arm i.
    plant: Any
    table: Any
    k: Any
    n_steps: Any
    velocity_bound: Any
    has_input: Any
    has_output: Any
    has_measurement_offset: Any
    events: Any
    next_event: Any
    nominal: Any
    state: Any
    measurement: Any
    error_integral: Any
    previous_action: Any
    returns: Any

    def __init__(
        self, config: EnvConfig, actuator: Actuator, plant: BulletPlant | PlantBatch, observation_space: spaces.Box
    ) -> None:
        self.config, self.actuator, self.plant = config, actuator, plant
        self.one = isinstance(plant, BulletPlant)
        n = 1 if self.one else len(plant.plants)  # type: ignore[union-attr]
        self.n = n
        self.layout = row_layout(config.obs_slices["time"].stop - 2 * N_JOINTS)
        self._integrate = "error_integral" in config.observation_extras
        self._remember = "previous_action" in config.observation_extras
        self._velocity_charged = config.reward_weights["velocity"] != 0.0
        self._extras, self._n_preview = config.observation_extras, len(config.preview_steps)
        self._every = np.arange(n)
        self._box = (observation_space.low, observation_space.high)
        if self.one:
            self.table = np.zeros((1, self.layout.width))
            self.k = self.n_steps = 0
            self.velocity_bound = 0.0
            self.has_input = self.has_output = self.has_measurement_offset = False
            self.events = []
            self.next_event = -1
            self.nominal = None
            self.state = self.measurement = np.zeros(2 * N_JOINTS)
            self.error_integral = self.previous_action = np.zeros(N_JOINTS)
            self.returns = dict.fromkeys(REWARD_TERMS, 0.0)
        else:
            self.table = np.zeros((n, 1, self.layout.width))
            self.k = np.zeros(n, dtype=np.int64)
            self.n_steps = np.zeros(n, dtype=np.int64)
            self.velocity_bound = np.zeros(n)
            self.has_input = np.zeros(n, dtype=bool)
            self.has_output = np.zeros(n, dtype=bool)
            self.has_measurement_offset = np.zeros(n, dtype=bool)
            self.events = [[] for _ in range(n)]
            self.next_event = np.full(n, -1, dtype=np.int64)
            self.nominal = [None] * n
            self.state = np.zeros((n, 2 * N_JOINTS))
            self.measurement = np.zeros((n, 2 * N_JOINTS))
            self.error_integral = np.zeros((n, N_JOINTS))
            self.previous_action = np.zeros((n, N_JOINTS))
            self.returns = np.zeros((n, _N_TERMS))

    # -- episodes -----------------------------------------------------------------------
    def adopt(self, arm: int, tables: EpisodeTables, nominal: RigidBodyModel, state: np.ndarray) -> None:
        """Start arm ``arm``'s episode (0 for one arm) from its tables, its nominal model and its true state (12,)."""
        rows, has_offset = tables.period_rows, tables.has_measurement_offset
        measurement = stages.with_offset(state, rows[0, self.layout.measurement], has_offset)
        events = list(tables.payload_events)
        next_event = events[0][0] if events else -1
        if self.one:
            self.table, self.k, self.n_steps = rows, 0, tables.n_steps
            self.velocity_bound = tables.velocity_bound
            self.has_input, self.has_output = tables.has_input, tables.has_output
            self.has_measurement_offset = has_offset
            self.events, self.next_event, self.nominal = events, next_event, nominal
            self.state, self.measurement = state, measurement
            self.error_integral = np.zeros(N_JOINTS)
            self.previous_action = np.zeros(N_JOINTS)
            self.returns = dict.fromkeys(REWARD_TERMS, 0.0)
            return
        length = rows.shape[0]
        if length > self.table.shape[1]:
            # The table only ever grows: an episode longer than any before.
            grown = np.zeros((self.n, length, self.layout.width))
            grown[:, : self.table.shape[1]] = self.table
            self.table = grown
        self.table[arm] = 0.0
        self.table[arm, :length] = rows
        self.k[arm], self.n_steps[arm] = 0, tables.n_steps
        self.velocity_bound[arm] = tables.velocity_bound
        self.has_input[arm], self.has_output[arm] = tables.has_input, tables.has_output
        self.has_measurement_offset[arm] = has_offset
        self.events[arm], self.next_event[arm], self.nominal[arm] = events, next_event, nominal
        self.state[arm], self.measurement[arm] = state, measurement
        self.error_integral[arm] = self.previous_action[arm] = 0.0
        self.returns[arm] = 0.0

    def place(self, state: np.ndarray) -> None:
        """One arm only: take the true state (12,) its plant was put in by hand, and measure it."""
        self.state = state
        row = self.table[self.k]
        self.measurement = stages.with_offset(state, row[self.layout.measurement], self.has_measurement_offset)

    def observe(self, select: Any = None, diverged: bool = False, held: Held | None = None) -> np.ndarray:
        """The observation of the arm (``diverged``: put finite and in bounds), or of a batch's ``select``ed arms
        after ``held``, the step just held for them (a diverged arm's put so).

        Where the held step's last period ran every one of those arms, the table rows it read are the observation's
        (no second gather).
        """
        extras, n_preview, width = self._extras, self._n_preview, self.layout.reference.stop
        if self.one:
            ref = self.table[self.k, :width]
            obs = assemble(extras, n_preview, self.measurement, ref, self.error_integral, self.previous_action)
            return stages.safe_observation(*self._box, obs) if diverged else obs
        if held is None:
            raise TypeError("a batch is observed after the step it held (held=)")
        stepped, last = held.periods[-1]
        if stepped.size == held.diverged.size:
            ref = last.row[:, :width]
        else:
            ref = self.table[self._every[select], self.k[select], :width]
        obs = assemble(
            extras, n_preview, self.measurement[select], ref, self.error_integral[select], self.previous_action[select]
        )
        if held.diverged.any():
            hit = np.flatnonzero(held.diverged)
            obs[hit] = stages.safe_observation(*self._box, obs[hit])
        return obs

    # -- the step -------------------------------------------------------------------------
    def hold(
        self,
        action: np.ndarray,
        arms: np.ndarray | None = None,
        command: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> Held:
        """Hold ``action`` for up to ``action_repeat`` control periods.

        Args:
            action: One arm's action (6,), or row r of (n, 6) for arm ``arms[r]``.
            arms: The batch's arms that step (None: one arm).
            command: One arm only: an inner loop, the period's command from the action (None: the action).

        Returns:
            The step's terms, reward, periods and ending (:class:`Held`).
        """
        # Without an inner loop the command is the action for every period: clipped once.
        held = clip(self.actuator, action) if command is None else None
        periods: list[tuple[Any, Period]] = []
        if self.one:
            terms: Any = dict.fromkeys(REWARD_TERMS, 0.0)
            actuator, nominal, n_steps = self.actuator, self.nominal, self.n_steps
            for _ in range(self.config.action_repeat):
                # An inner loop commands every period anew; a bare action is held as clipped.
                clipped = clip(actuator, command(action)) if held is None else held  # type: ignore[misc]
                m = self.measurement
                actuation = drive(actuator, clipped, m[:N_JOINTS], m[N_JOINTS:], nominal)
                period = self._period(actuation, None, terms)
                periods.append((None, period))
                # An episode that ends inside a policy period makes its last step shorter.
                if period.diverged or period.k >= n_steps:
                    break
            return self._ending(action, None, terms, periods, period.diverged)
        rows = _rows(arms, slice(None), self.n)  # type: ignore[arg-type]
        terms = np.zeros((arms.size, _N_TERMS))  # type: ignore[union-attr]
        diverged = np.zeros(arms.size, dtype=bool)  # type: ignore[union-attr]
        every_row = self._every if arms.size == self.n else np.arange(arms.size)  # type: ignore[union-attr]
        last = self.config.action_repeat - 1
        for index in range(last + 1):
            period = self._period(self._actuation(held, rows), rows, terms)  # type: ignore[arg-type]
            stepping = every_row if isinstance(rows.stepping, slice) else rows.stepping
            periods.append((stepping, period))
            diverged[rows.stepping] = period.diverged
            if index == last:
                break
            running = ~period.diverged & (period.k < self.n_steps[rows.going])
            if not running.any():
                break
            if not running.all():
                rows = _rows(arms, stepping[running], self.n)  # type: ignore[arg-type]
        return self._ending(action, arms, terms, periods, diverged)

    def _actuation(self, held: tuple[np.ndarray, np.ndarray], rows: Rows) -> Actuation:
        """The held command's actuation at the measured state of the stepping arms (one arm: :meth:`hold`)."""
        stepping = rows.stepping
        command = held if isinstance(stepping, slice) else (held[0][stepping], held[1][stepping])
        m = self.measurement[rows.select]
        if not self.actuator.linearize:
            nominal: Any = ()
        else:
            nominal = (
                self.nominal if isinstance(rows.select, slice) else [self.nominal[arm] for arm in rows.going.tolist()]
            )
        return drive(self.actuator, command, m[:, :N_JOINTS], m[:, N_JOINTS:], nominal)

    def _period(self, actuation: Actuation, rows: Rows | None, terms: Any) -> Period:
        """One control period: disturb -> payload events -> simulate -> measure -> cost; adds its terms."""
        config, layout = self.config, self.layout
        tau = actuation.torque
        if rows is None:
            k = self.k
            row = self.table[k + 1]  # everything this period reads from the tables, in one row
            disturbance = row[layout.input]
            # stages.with_offset on one arm's Python bools, inline: the hot path's calls cost more than its adds.
            applied = tau + disturbance if self.has_input else tau
            if k == self.next_event:
                self._pick_up(None, None)
            state = self.plant.step(applied)  # type: ignore[call-arg]
            k += 1
            self.k = k
            q, ref = state[:N_JOINTS], row[:N_JOINTS]
            y = q + row[layout.output] if self.has_output else q
            measurement = state + row[layout.measurement] if self.has_measurement_offset else state
            self.state, self.measurement = state, measurement
        else:
            going, select = rows.going, rows.select
            k = self.k[select]
            row = self.table[going, k + 1]
            disturbance = row[:, layout.input]
            applied = stages.with_offset(tau, disturbance, self.has_input[select])
            state = self.state[select]
            due = np.flatnonzero(k == self.next_event[select])  # -1: no event left, never a period
            if due.size:
                state = state.copy()
                for r in due:
                    state[r] = self._pick_up(int(going[r]), state[r])
            state = self.plant.step(going, state, applied)  # type: ignore[call-arg]
            k = k + 1
            self.k[select] = k
            self.state[select] = state
            q, ref = state[:, :N_JOINTS], row[:, :N_JOINTS]
            y = stages.with_offset(q, row[:, layout.output], self.has_output[select])
            measurement = stages.with_offset(state, row[:, layout.measurement], self.has_measurement_offset[select])
            self.measurement[select] = measurement
        error = y - ref
        within = stages.healthy(config, state, error)
        if rows is None:
            diverged = any_diverged = not within
        else:
            diverged = ~within
            any_diverged = not within.all()
        velocity_error = state[..., N_JOINTS:] - row[..., N_JOINTS : 2 * N_JOINTS] if self._velocity_charged else None
        self._charge(terms, rows, diverged, any_diverged, k, error, velocity_error, tau)
        if self._integrate:
            self._integrated(rows, diverged, any_diverged, measurement, ref)
        return record(
            Period,
            (
                error,
                q - ref,
                tau,
                disturbance,
                actuation.clipped,
                actuation.saturated,
                k * config.control_dt,
                diverged,
                k,
                row,
            ),
        )

    def _pick_up(self, arm: int | None, state: np.ndarray | None) -> np.ndarray | None:
        """Arm ``arm`` of the batch (true state ``state``, (12,)), or the one arm (None, None), picks up the payloads
        due before this period; returns the batch arm's true state after the reload."""
        if arm is None:
            due, self.next_event = due_payloads(self.events, self.k)
            for mass, offset in due:
                self.plant.pick_up(mass, offset)  # type: ignore[call-arg]
            return None
        due, self.next_event[arm] = due_payloads(self.events[arm], int(self.k[arm]))
        for mass, offset in due:
            state = self.plant.pick_up(arm, state, mass, offset)  # type: ignore[call-arg]
        return state

    def _charge(
        self,
        terms: Any,
        rows: Rows | None,
        diverged: Any,
        any_diverged: bool,
        k: Any,
        error: np.ndarray,
        velocity_error: np.ndarray | None,
        tau: np.ndarray,
    ) -> None:
        """Add one period's weighted, time-integrated costs to ``terms`` (a diverged period: only its charge)."""
        config = self.config
        if rows is None:
            if diverged:
                terms["divergence"] -= stages.divergence_cost(config, self.velocity_bound, self.n_steps - k)
                return
            tracking, velocity, effort = stages.period_costs(config, error, velocity_error, tau, self.velocity_bound)
            terms["tracking"] -= tracking
            if velocity_error is not None:
                # Skipped at weight 0: 0.0 - 0 * v * dt leaves the term at exactly 0.0 anyway.
                terms["velocity"] -= velocity
            terms["effort"] -= effort
            return
        stepping, going = rows.stepping, rows.going
        bound = self.velocity_bound[rows.select]
        tracking, velocity, effort = stages.period_costs(config, error, velocity_error, tau, bound)
        charged = [(TRACKING, tracking), (EFFORT, effort)]
        if velocity_error is not None:
            charged.insert(1, (VELOCITY, velocity))
        for term, cost in charged:
            # A diverged period charges only the divergence term (x - 0.0 is x, bit for bit).
            terms[stepping, term] -= np.where(diverged, 0.0, cost) if any_diverged else cost
        if any_diverged:
            hit = np.flatnonzero(diverged)
            left = (self.n_steps[going[hit]] - k[hit]).astype(np.float64)
            rows_hit = hit if isinstance(stepping, slice) else stepping[hit]
            terms[rows_hit, DIVERGENCE] -= stages.divergence_cost(config, bound[hit], left)

    def _integrated(
        self, rows: Rows | None, diverged: Any, any_diverged: bool, measurement: np.ndarray, ref: np.ndarray
    ) -> None:
        """Advance the ``error_integral`` block of the arms that did not diverge."""
        if rows is None:
            if not diverged:
                measured_q = measurement[:N_JOINTS]
                self.error_integral = stages.integrated_error(self.config, self.error_integral, measured_q, ref)
            return
        select = rows.select
        before = self.error_integral[select]
        integral = stages.integrated_error(self.config, before, measurement[:, :N_JOINTS], ref)
        if any_diverged:
            integral[diverged] = before[diverged]
        self.error_integral[select] = integral

    def _ending(self, action: np.ndarray, arms: Any, terms: Any, periods: list[Any], diverged: Any) -> Held:
        """After the held periods: the action remembered, the returns summed, the reward and the episode's end."""
        remembered = clip(self.actuator, action)[0] if self._remember else None
        if self.one:
            if remembered is not None:
                # A fresh array: the actuation's own command may be the torque an info holds.
                self.previous_action = remembered
            returns = self.returns
            returns["tracking"] += terms["tracking"]
            returns["velocity"] += terms["velocity"]
            returns["effort"] += terms["effort"]
            returns["divergence"] += terms["divergence"]
            reward = stages.total_reward(terms["tracking"], terms["velocity"], terms["effort"], terms["divergence"])
            return record(Held, (terms, reward, periods, diverged, self.k >= self.n_steps and not diverged))
        select = slice(None) if arms.size == self.n else arms
        if remembered is not None:
            self.previous_action[select] = remembered
        self.returns[select] += terms
        reward = stages.total_reward(terms[:, TRACKING], terms[:, VELOCITY], terms[:, EFFORT], terms[:, DIVERGENCE])
        return record(Held, (terms, reward, periods, diverged, (self.k[select] >= self.n_steps[select]) & ~diverged))
