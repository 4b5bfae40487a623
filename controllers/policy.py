"""Policy adapters: any control law behind SB3's ``predict`` signature.

The same evaluator then runs CTC, PFC and SB3 models. An adapter reads only the
observation (through its published layout), resets the law at episode start,
and works in both action modes: in torque mode it linearizes with its *own*
nominal model, tau = A_hat(q) u + H_hat(q, qd), exactly as the env's outer
loop would.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Protocol

import numpy as np

from controllers.ctc import TEXTBOOK_OMEGA, ComputedTorqueGains, ComputedTorqueLaw
from controllers.observation import ObservationLayout
from controllers.pfc import PAPER_COINCIDENCE, PAPER_SMOOTHING, PFCDesign, PFCLaw, design_pfc
from puma_envs.actuation import Actuator, actuate, applied_acceleration
from puma_envs.constants import N_JOINTS
from puma_envs.env import ACTION_MODES
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel


class ControlLaw(Protocol):
    """An outer-loop law: joint accelerations from decoded observations."""

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """Start an episode from the decoded first observation."""
        ...

    def acceleration(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """The outer-loop acceleration u (rad/s^2), shape (6,), for this control period."""
        ...

    def applied(self, u: np.ndarray) -> None:
        """Told the acceleration really applied this period (after residuals and saturation)."""
        ...


class TorqueLaw(Protocol):
    """A law that asks for joint torques itself (it holds its own model), e.g. adaptive CTC.

    Marked by ``OUTPUT = "torque"``. In outer-loop mode the adapter converts its
    torque into u = A_hat^-1 (tau - H_hat) through the nominal model, which the
    env's linearizer turns back into the same torque.
    """

    OUTPUT: str

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """Start an episode from the decoded first observation."""
        ...

    def torque(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Joint torque (N m), shape (6,), for this control period."""
        ...

    def applied_torque(self, tau: np.ndarray) -> None:
        """Told the torque really applied this period (N m), after residuals and saturation."""
        ...


class Policy(Protocol):
    """What the evaluator runs: SB3's ``predict``."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


class AchievableAcceleration:
    """The outer-loop acceleration the actuators can deliver, by the nominal model.

    Replays the env's clip -> linearize -> saturate path
    (:func:`puma_envs.actuation.applied_acceleration`) with the controller's own
    model: u_eff = A_hat^-1 (sat(A_hat clip(u) + H_hat) - H_hat). Returns the
    input object itself when nothing is limited.

    Args:
        model: The controller's nominal model.
        torque_limits: The env's torque limits (N m), or None.
        accel_limits: The env's outer-loop action bounds (rad/s^2), or None.
    """

    def __init__(
        self, model: RigidBodyModel, torque_limits: np.ndarray | None, accel_limits: np.ndarray | None
    ) -> None:
        self._model = model
        bound = np.full(N_JOINTS, np.inf) if accel_limits is None else np.asarray(accel_limits, dtype=float)
        limits = None if torque_limits is None else np.asarray(torque_limits, dtype=float)
        self._actuator = Actuator(action_bound=bound, torque_limits=limits, linearize=True)

    def __call__(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> np.ndarray:
        return applied_acceleration(self._actuator, u, q, qd, self._model)


class ControllerPolicy:
    """A control law behind SB3's ``predict``, for one env or a vector of them.

    Args:
        make_law: Builds a fresh law (one per env in a vector): a :class:`ControlLaw`
            (accelerations) or a :class:`TorqueLaw` (torques).
        layout: The env's observation layout.
        action_mode: The env's action mode, one of ``("torque", "outer_loop")``.
        nominal: Parameters of the model used to linearize in torque mode (and,
            for a torque law, to convert its torque in outer-loop mode).
        name: Label for reports.
        actuator: The env's actuator (bounds and mode), so a torque law is told
            the torque the actuators really deliver; None = the torque it asked for.
    """

    def __init__(
        self,
        make_law: Callable[[], ControlLaw | TorqueLaw],
        layout: ObservationLayout,
        action_mode: str,
        nominal: ArmParameters = PAPER_ARM,
        name: str = "controller",
        actuator: Actuator | None = None,
    ) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.name = name
        self.layout = layout
        self.action_mode = action_mode
        self._make_law = make_law
        # Built now, not at the first step: assembling a law (e.g. PFC's matrix)
        # is set-up cost, and must not land inside a timed control step.
        self._laws: list[Any] = [make_law()]
        self._torque_law = getattr(self._laws[0], "OUTPUT", "acceleration") == "torque"
        needs_model = action_mode == "torque" or self._torque_law
        self._model = RigidBodyModel(nominal) if needs_model else None
        self._actuator = actuator
        # Only a law that integrates what was applied (an observer) needs the actuators replayed.
        self._uses_applied = bool(getattr(self._laws[0], "USES_APPLIED", True))
        # What the last law_action saw and returned, per env (for applied()).
        self._last: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for one observation (6,) or a batch (n_envs, obs_dim).

        A law is reset when ``episode_start`` is true for its env, or when the
        observation's time is 0 (so plain ``env.reset`` loops need no flag).
        ``state`` is passed through; ``deterministic`` is ignored (the laws are).
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim == 1:
            first = episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0])
            return self._act(0, obs, first), state
        flags = np.zeros(len(obs), dtype=bool)
        if episode_start is not None:
            flags = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (len(obs),))
        return np.stack([self._act(i, row, bool(flags[i])) for i, row in enumerate(obs)]), state

    def _act(self, index: int, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        """One env's action."""
        return self.law_action(obs, index, episode_start)[0]

    def law_action(self, obs: np.ndarray, index: int = 0, episode_start: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The law's action for one observation, and the outer-loop acceleration behind it.

        Args:
            obs: One observation, shape (obs_dim,).
            index: Which env of a vector (each has its own law).
            episode_start: Reset the law first (also done when the time is 0).

        Returns:
            (action in the env's units, u in rad/s^2), each shape (6,).
        """
        while len(self._laws) <= index:
            self._laws.append(self._make_law())
        law = self._laws[index]
        parts = self.layout.split(obs)
        if episode_start or parts["time"] == 0.0:
            law.reset(parts)
        if self._torque_law:
            return self._torque_action(law, parts, index)
        u = law.acceleration(parts)
        if self._model is not None:
            return self._model.inverse_dynamics(parts["q"], parts["qd"], u), u
        return u, u

    def _torque_action(self, law: Any, parts: dict[str, np.ndarray], index: int) -> tuple[np.ndarray, np.ndarray]:
        """A torque law's action in the env's units; the law is told what the actuators will deliver."""
        assert self._model is not None  # built for every torque law; an invariant, not input
        q, qd = parts["q"], parts["qd"]
        tau = law.torque(parts)
        u = self._model.forward_dynamics(q, qd, tau)
        action = tau if self.action_mode == "torque" else u
        if self._actuator is not None and self._uses_applied:
            law.applied_torque(actuate(self._actuator, action, q, qd, self._model).torque)
        self._last[index] = (q.copy(), qd.copy(), u)
        return action, u

    @property
    def uses_applied(self) -> bool:
        """Whether the law has an internal model to drive with the applied acceleration (PFC yes, CTC no)."""
        return self._uses_applied

    def applied(self, u: np.ndarray, index: int = 0) -> None:
        """Tell env ``index``'s law which acceleration was really applied (see :class:`ControlLaw`).

        A torque law is told the torque of that acceleration by the nominal
        model, A_hat(q) u + H_hat(q, qd), at the state its last action saw.
        """
        law = self._laws[index]
        if not self._torque_law:
            law.applied(u)
            return
        q, qd, asked = self._last[index]
        if u is asked:
            return  # the law already knows (law_action told it)
        assert self._model is not None
        law.applied_torque(self._model.inverse_dynamics(q, qd, u))


def ctc_paper_policy(
    layout: ObservationLayout, action_mode: str, nominal: ArmParameters = PAPER_ARM
) -> ControllerPolicy:
    """``ctc-paper``: eq. 18 with Table 4 gains, no feedforward."""
    return ControllerPolicy(
        partial(ComputedTorqueLaw, ComputedTorqueGains.paper()), layout, action_mode, nominal, name="ctc-paper"
    )


def ctc_policy(
    layout: ObservationLayout,
    action_mode: str,
    nominal: ArmParameters = PAPER_ARM,
    omega: float | Sequence[float] = TEXTBOOK_OMEGA,
) -> ControllerPolicy:
    """``ctc``: textbook CTC with feedforward, critically damped at ``omega`` (rad/s)."""
    gains = ComputedTorqueGains.critically_damped(omega)
    return ControllerPolicy(partial(ComputedTorqueLaw, gains), layout, action_mode, nominal, name="ctc")


def pfc_policy(
    layout: ObservationLayout,
    action_mode: str,
    nominal: ArmParameters = PAPER_ARM,
    smoothing: float = PAPER_SMOOTHING,
    design: PFCDesign | None = None,
    name: str = "pfc",
    achievable: AchievableAcceleration | None = None,
) -> ControllerPolicy:
    """``pfc``: the paper's PFC (coincidence points from ``design``, set point from the preview).

    Args:
        layout: The env's observation layout.
        action_mode: The env's action mode.
        nominal: The model used to linearize in torque mode.
        smoothing: Normalized smoothing weight (used when ``design`` is None).
        design: Full design; default the paper's with ``smoothing``.
        name: Label for reports.
        achievable: Anti-windup model of the actuators (None: the paper's PFC, none).
    """
    design = design or PFCDesign(ts=layout.control_dt, coincidence=PAPER_COINCIDENCE, smoothing=smoothing)
    if abs(design.ts - layout.control_dt) > 1e-12:
        raise ValueError(f"PFC designed for Ts = {design.ts} s but the env steps every {layout.control_dt} s")
    gains = design_pfc(design)
    rows = layout.preview_rows(design.coincidence)
    return ControllerPolicy(partial(PFCLaw, gains, rows, achievable), layout, action_mode, nominal, name=name)


def pfc_robust_policy(env: Any) -> ControllerPolicy:
    """``pfc-robust``: PFC with a degree-1 error fit and anti-windup from the env's known limits.

    Degree 1 keeps the loop stable for plants up to ~20x heavier than the model
    (degree 2: ~5x); the anti-windup drives the internal model with the
    acceleration the saturated actuators deliver.
    """
    base = getattr(env, "unwrapped", env)
    layout = ObservationLayout.from_env(env)
    nominal = nominal_arm(env)
    design = PFCDesign(ts=layout.control_dt, smoothing=PAPER_SMOOTHING, error_degree=1)
    accel = None if base.action_mode == "torque" else np.asarray(base.action_space.high, dtype=float)
    achievable = AchievableAcceleration(RigidBodyModel(nominal), base.torque_limits, accel)
    return pfc_policy(layout, base.action_mode, nominal, design=design, name="pfc-robust", achievable=achievable)


def nominal_arm(env: Any) -> ArmParameters:
    """The nominal model's parameters the env publishes (the paper's arm if it publishes none)."""
    model = getattr(getattr(env, "unwrapped", env), "nominal_model", None)
    return model.arm if model is not None else PAPER_ARM
