"""Speed work keeps every trajectory bit-identical: fixed runs against their recorded traces."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden_traces import ALL_CASES, GOLDEN, trace


@pytest.mark.parametrize("name", sorted(ALL_CASES))
def test_trajectory_is_bit_identical_to_its_golden_trace(name: str) -> None:
    """Observations and rewards of a fixed (scenario, seed, actions) run equal the recorded ones bit for bit."""
    expected = np.load(GOLDEN)[name]
    actual = trace(name)
    assert actual.shape == expected.shape
    if not np.array_equal(actual, expected):
        diff = np.max(np.abs(actual - expected))
        first = int(np.argmax(np.any(actual != expected, axis=1)))
        pytest.fail(f"{name}: differs from row {first} on, max |difference| {diff:.3g}")
