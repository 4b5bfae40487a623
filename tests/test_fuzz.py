"""Property-based input checks: every generated input works or raises the documented ValueError."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puma_envs.constants import N_JOINTS
from puma_envs.env import OBSERVATION_EXTRAS, PumaTrackingEnv
from puma_envs.scenario import Scenario, ScenarioError

FAST = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    # The same examples on every run, so make test passes or fails the same way everywhere; PUMA_FUZZ_RANDOM=1
    # draws new ones (a random draw found control_dt=4e-30, now refused).
    derandomize=os.environ.get("PUMA_FUZZ_RANDOM", "") != "1",
)
"""40 examples per property, no deadline (the machine's speed must not matter); PUMA_FUZZ_RANDOM=1 draws new ones."""

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
)
vectors = st.one_of(numbers, st.lists(numbers, min_size=0, max_size=8))


@pytest.fixture(scope="module")
def env() -> PumaTrackingEnv:
    """One env for the action fuzzing (building PyBullet per example would dominate the run)."""
    e = PumaTrackingEnv(scenario="train", observation_extras=OBSERVATION_EXTRAS, action_repeat=3)
    yield e
    e.close()


@FAST
@given(action=st.one_of(vectors, st.lists(st.floats(-1e12, 1e12), min_size=N_JOINTS, max_size=N_JOINTS)))
def test_any_action_steps_or_raises_value_error(env: PumaTrackingEnv, action: object) -> None:
    """A step takes 6 finite reals (clipped to the box) and refuses anything else with a ValueError saying why."""
    env.reset(seed=0)
    try:
        obs, reward, terminated, _, info = env.step(action)
    except ValueError as exc:
        assert "action must" in str(exc)
        return
    # Accepted: the observation is finite and in bounds unless the episode ended with a reason.
    assert np.isfinite(reward)
    if terminated:
        assert info["termination_reason"]
    assert env.observation_space.contains(obs)


kwarg_values = {
    "action_mode": st.one_of(st.sampled_from(["torque", "outer_loop"]), st.text(max_size=5)),
    "control_dt": numbers,
    "substeps": numbers,
    "action_repeat": numbers,
    "torque_limits": vectors,
    "accel_limits": vectors,
    "preview_steps": st.one_of(vectors, st.lists(st.integers(-5, 40), max_size=4)),
    "observation_extras": st.one_of(st.lists(st.sampled_from([*OBSERVATION_EXTRAS, "memory"]), max_size=4), numbers),
    "reward_weights": st.one_of(st.dictionaries(st.sampled_from(["tracking", "effort", "x"]), numbers), numbers),
}


@FAST
@given(kwargs=st.fixed_dictionaries({}, optional=kwarg_values))
def test_any_constructor_arguments_build_an_env_or_raise_value_error(kwargs: dict) -> None:
    """Constructor arguments either build a working env or raise a ValueError naming the argument."""
    try:
        env = PumaTrackingEnv(**kwargs)
    except ValueError as exc:
        message = str(exc)
        assert any(name in message for name in (*kwargs, "reward term", "reward weight")), message
        return
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


scenario_fields = {
    "duration": numbers,
    "reference": st.one_of(
        st.fixed_dictionaries(
            {"kind": st.sampled_from(["point_to_point", "multisine", "spline"])},
            optional={"target": vectors, "amplitude": vectors, "move_duration": numbers},
        ),
        numbers,
    ),
    "disturbances": st.one_of(
        st.lists(
            st.fixed_dictionaries(
                {"kind": st.sampled_from(["output_step", "torque_step", "sensor_noise", "laser"])},
                optional={"start": numbers, "amplitude": vectors, "duration": numbers},
            ),
            max_size=3,
        ),
        numbers,
    ),
    "mismatch": st.one_of(
        st.lists(
            st.fixed_dictionaries(
                {"kind": st.sampled_from(["payload", "scale_inertia", "friction"])},
                optional={"mass": numbers, "factor": vectors, "viscous": vectors},
            ),
            max_size=2,
        ),
        numbers,
    ),
}


@FAST
@given(raw=st.fixed_dictionaries({"name": st.text(max_size=6)}, optional=scenario_fields))
def test_any_scenario_file_parses_or_raises_scenario_error(raw: dict) -> None:
    """A scenario description is valid (and samples) or raises ScenarioError (a ValueError) naming a field."""
    try:
        scenario = Scenario.from_json(raw)
    except ScenarioError as exc:
        assert isinstance(exc, ValueError) and str(exc)
        return
    episode = scenario.sample(np.random.default_rng(0), 1e-3)
    assert np.all(np.isfinite(episode.schedule.input_torque))
