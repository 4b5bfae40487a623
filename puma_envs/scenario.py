"""Scenarios: what happens in an episode, described once, replayed identically.

A :class:`Scenario` is a frozen description (reference, duration and, as the
scenario work grows, disturbances, plant mismatch and noise). Sampling it with
the env's RNG gives an :class:`Episode`: the concrete schedule one episode
follows. The same (scenario, seed) gives the same episode for every policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puma_envs.constants import (
    CONTROL_DT,
    N_JOINTS,
    PAPER_BLEND_DURATION,
    PAPER_EPISODE_DURATION,
    PAPER_MOVE_DURATION,
    PAPER_TARGET,
)
from puma_envs.model import PAPER_ARM, ArmParameters
from puma_envs.reference import PointToPoint, Reference


@dataclass(frozen=True)
class Episode:
    """The concrete schedule of one episode (a sampled scenario).

    Attributes:
        reference: The joint trajectory to follow.
        duration: Episode length (s).
        plant: Parameters of the simulated arm.
        nominal: Parameters of the model the linearizer and controllers use.
        q0: Initial joint angles (rad), shape (6,).
        qd0: Initial joint speeds (rad/s), shape (6,).
    """

    reference: Reference
    duration: float
    plant: ArmParameters
    nominal: ArmParameters
    q0: np.ndarray
    qd0: np.ndarray


@dataclass(frozen=True)
class Scenario:
    """A frozen description of an episode.

    Attributes:
        name: Registry name.
        reference: The reference motion.
        duration: Episode length (s); at least one control step.
        description: One line for reports and the README.
    """

    name: str
    reference: PointToPoint
    duration: float
    description: str = ""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration) and self.duration >= CONTROL_DT):
            raise ValueError(f"duration must be finite and >= {CONTROL_DT} s, got {self.duration}")

    def sample(self, rng: np.random.Generator) -> Episode:
        """Draw this scenario's concrete episode.

        Args:
            rng: The env's generator (``env.np_random``); the only source of randomness.

        Returns:
            The episode schedule. The nominal scenarios draw nothing from ``rng``.
        """
        q0, qd0, _ = self.reference.sample(np.zeros(1))
        return Episode(
            reference=self.reference,
            duration=self.duration,
            plant=PAPER_ARM,
            nominal=PAPER_ARM,
            q0=q0[0],
            qd0=qd0[0],
        )


PAPER_REFERENCE = PointToPoint(
    start=(0.0,) * N_JOINTS,
    target=PAPER_TARGET,
    t_start=0.0,
    move_duration=PAPER_MOVE_DURATION,
    blend_duration=PAPER_BLEND_DURATION,
    profile="trapezoid",
)
"""The paper's tracking motion [VM05 Sec. 5]; profile and timing are our choice
(see ``PAPER_MOVE_DURATION`` in :mod:`puma_envs.constants`)."""

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper-tracking",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            description="Paper Sec. 5 tracking test: exact model, no disturbance.",
        ),
    )
}
"""Registered scenarios by name."""


def list_scenarios() -> list[str]:
    """Names of the registered scenarios, sorted."""
    return sorted(SCENARIOS)


def resolve_scenario(scenario: str | Scenario) -> Scenario:
    """Turn a registry name or a ``Scenario`` into a ``Scenario``.

    Raises:
        ValueError: If the name is unknown (the message lists the registered names).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str) and scenario in SCENARIOS:
        return SCENARIOS[scenario]
    raise ValueError(f"unknown scenario {scenario!r}; registered scenarios: {list_scenarios()}")
