"""Reference trajectories are consistent: qd and qdd are the derivatives of q."""

from __future__ import annotations

import numpy as np
import pytest

from puma_envs.constants import PAPER_TARGET
from puma_envs.reference import PROFILES, PointToPoint
from puma_envs.scenario import PAPER_REFERENCE


def _motion(profile: str) -> PointToPoint:
    return PointToPoint(
        start=(0.1, -0.2, 0.3, 0.0, 0.5, -0.5),
        target=(1.0, 0.4, -0.6, 1.5, -0.5, 0.5),
        t_start=0.2,
        move_duration=1.2,
        blend_duration=0.3,
        profile=profile,
    )


@pytest.mark.parametrize("profile", PROFILES)
def test_velocity_and_acceleration_are_derivatives_of_position(profile: str) -> None:
    """Central differences of q give qd, and of qd give qdd (to O(h^2))."""
    ref = _motion(profile)
    h = 1e-6
    t = np.linspace(0.0, 1.6, 801)
    q_plus, qd_plus, _ = ref.sample(t + h)
    q_minus, qd_minus, _ = ref.sample(t - h)
    _, qd, qdd = ref.sample(t)
    np.testing.assert_allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6)
    np.testing.assert_allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-4)


@pytest.mark.parametrize("profile", PROFILES)
def test_motion_is_rest_to_rest_with_continuous_acceleration(profile: str) -> None:
    """The motion starts and ends at rest, reaches the target, and its acceleration never jumps."""
    ref = _motion(profile)
    t = np.arange(0.0, 1.8, 1e-4)
    q, qd, qdd = ref.sample(t)
    np.testing.assert_allclose(q[0], ref.start)
    np.testing.assert_allclose(q[-1], ref.target)
    np.testing.assert_allclose(qd[[0, -1]], 0.0)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0)
    # Continuity: the largest change between neighbouring samples shrinks with
    # the spacing (bounded jerk); a jump in qdd would not shrink.
    _, _, qdd_fine = ref.sample(np.arange(0.0, 1.8, 1e-5))
    coarse = np.max(np.abs(np.diff(qdd, axis=0)))
    fine = np.max(np.abs(np.diff(qdd_fine, axis=0)))
    assert fine < 0.2 * coarse


def test_trapezoid_cruises_at_the_predicted_speed() -> None:
    """Between the blends the velocity is constant at delta / (T - t_blend)."""
    ref = _motion("trapezoid")
    _, qd, qdd = ref.sample(np.array([0.2 + 0.6]))
    delta = np.subtract(ref.target, ref.start)
    np.testing.assert_allclose(qd[0], delta / (1.2 - 0.3), rtol=1e-12)
    np.testing.assert_allclose(qdd[0], 0.0, atol=1e-12)


def test_paper_reference_reaches_the_paper_targets_in_one_second() -> None:
    """The default episode's reference goes from 0 to [1.2, 0.7, 0.5, 0.3, 0.65, 0.35] rad and rests."""
    reference = PAPER_REFERENCE.draw(np.random.default_rng(0), 2.0)
    q, qd, _ = reference.sample(np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(q[1:], [PAPER_TARGET, PAPER_TARGET])
    np.testing.assert_allclose(qd[1:], 0.0)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("profile", "cubic", "profile must be one of"),
        ("move_duration", 0.0, "move_duration must be > 0"),
        ("blend_duration", 0.7, "blend_duration must be in"),
        ("t_start", -1.0, "t_start must be >= 0"),
        ("target", (1.0, 2.0), "6 joint angles"),
        ("target", (np.nan,) * 6, "must be finite"),
    ],
)
def test_bad_reference_parameters_are_rejected(field: str, value: object, message: str) -> None:
    """Invalid motion parameters raise ValueError naming the allowed values."""
    kwargs = {
        "start": (0.0,) * 6,
        "target": (1.0,) * 6,
        "t_start": 0.0,
        "move_duration": 1.0,
        "blend_duration": 0.25,
        "profile": "trapezoid",
    }
    kwargs[field] = value
    with pytest.raises(ValueError, match=message):
        PointToPoint(**kwargs)
