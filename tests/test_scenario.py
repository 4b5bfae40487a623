"""Scenarios: JSON round trips, validation, and identical schedules for every policy."""

from __future__ import annotations

import json
import subprocess
import sys
from itertools import pairwise
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from puma_envs.constants import JOINT_LOWER, JOINT_UPPER, N_JOINTS
from puma_envs.env import PumaTrackingEnv
from puma_envs.reference import MultiSineSpec, RandomPointToPointSpec
from puma_envs.scenario import EVALUATION_SUITES, SCENARIOS, Scenario, evaluation_suite, resolve_scenario
from puma_envs.spec import ScenarioError

REQUIRED = {"paper-tracking", "paper-output-disturbance", "paper-model-error", "train", "robustness", "generalization"}


def test_registry_lists_the_paper_training_and_held_out_scenarios() -> None:
    """list_scenarios() names the paper tests, the training distribution and two held-out suites."""
    assert set(puma_envs.list_scenarios()) >= REQUIRED
    assert set(EVALUATION_SUITES) >= {"paper", "robustness", "generalization"}


def test_evaluation_seeds_are_fixed_and_held_out_from_training() -> None:
    """Evaluation suites are fixed lists whose seeds never fall in the training range (< 1000)."""
    for suite in ("robustness", "generalization"):
        pairs = evaluation_suite(suite)
        assert len(pairs) >= 10 and all(seed >= 1000 for _, seed in pairs)
        assert all(name in SCENARIOS for name, _ in pairs)
    with pytest.raises(ValueError, match="suites"):
        evaluation_suite("nope")


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_json_round_trip_preserves_scenario_and_hash(name: str, tmp_path: Path) -> None:
    """to_json -> text -> from_json, and to_file -> from_file, give an equal scenario with the same hash."""
    scenario = SCENARIOS[name]
    again = Scenario.from_json(json.loads(json.dumps(scenario.to_json())))
    assert again == scenario and again.hash == scenario.hash
    path = tmp_path / f"{name}.json"
    scenario.to_file(path)
    from_file = Scenario.from_file(path)
    assert from_file == scenario and from_file.hash == scenario.hash


def test_hash_follows_content_not_name() -> None:
    """Renaming keeps the hash; changing what happens changes it."""
    raw = SCENARIOS["paper-output-disturbance"].to_json()
    renamed = Scenario.from_json({**raw, "name": "other", "description": "x"})
    assert renamed.hash == SCENARIOS["paper-output-disturbance"].hash
    raw["disturbances"][0]["amplitude"] = 0.1
    assert Scenario.from_json(raw).hash != renamed.hash


def test_all_scenario_hashes_differ() -> None:
    """No two registered scenarios describe the same episode distribution."""
    hashes = [s.hash for s in SCENARIOS.values()]
    assert len(set(hashes)) == len(hashes)


def _base() -> dict:
    return SCENARIOS["paper-output-disturbance"].to_json()


def _mutate(path: str, value: object) -> dict:
    raw = _base()
    target = raw
    keys = path.split(".")
    for key in keys[:-1]:
        target = target[int(key)] if isinstance(target, list) else target[key]
    last = keys[-1]
    if isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return raw


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("duration", -1.0, r"duration: -1 is outside the allowed range \(0, 600\] s"),
        ("duration", "two", "duration: expected a number"),
        ("reference.kind", "spline", r"reference.kind: must be one of \['multisine', 'point_to_point'"),
        ("reference.target", [1.2, 0.7, 0.5], r"reference.target: expected one value or a list of 6"),
        (
            "reference.target",
            [1.2, -1.0, 0.5, 0.3, 0.65, 0.35],
            r"reference.target\[1\]: .*beyond joint 2's limits \[-0.7854, 3.927\] rad",
        ),
        ("reference.move_duration", 0.0, r"reference.move_duration: 0 is outside the allowed range \[0.05, 600\] s"),
        ("reference.profile", "cubic", r"reference.profile: must be one of \('trapezoid', 'quintic'\)"),
        ("disturbances.0.amplitude", 5.0, r"disturbances\[0\].amplitude: 5 is outside the allowed range \[-1, 1\] rad"),
        ("disturbances.0.amplitude", {"uniform": [0.5, 0.1]}, r"disturbances\[0\].amplitude: range .* low <= high"),
        ("disturbances.0.start", 3.0, r"disturbances\[0\].start: may reach 3 s, outside the episode \[0, 2\) s"),
        ("disturbances.0.kind", "earthquake", r"disturbances\[0\].kind: must be one of"),
        ("disturbances.0.colour", "red", r"disturbances\[0\]: unknown keys \['colour'\]"),
        (
            "mismatch",
            [{"kind": "payload", "mass": 50.0}],
            r"mismatch\[0\].mass: 50 is outside the allowed range \[0, 10\] kg",
        ),
        (
            "mismatch",
            [{"kind": "scale_inertia", "factor": [1, 1, 1, 1, 1, 0]}],
            r"mismatch\[0\].factor\[5\]: 0 is outside",
        ),
        ("mismatch", [{"kind": "friction", "viscous": -1}], r"mismatch\[0\].viscous: -1 is outside the allowed range"),
        ("mismatch", {"kind": "payload"}, "mismatch: expected a list"),
        ("name", "", "name: expected a non-empty string"),
    ],
)
def test_malformed_scenarios_name_the_field_and_the_allowed_range(path: str, value: object, message: str) -> None:
    """Bad scenario fields raise ScenarioError (a ValueError) naming the field and what is allowed."""
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_json(_mutate(path, value))


def test_bad_scenario_file_fails_before_anything_changes(tmp_path: Path) -> None:
    """A malformed file is rejected with the file and field named; the running env keeps its scenario and episode."""
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_mutate("disturbances.0.amplitude", 3.0)))
    with pytest.raises(ValueError, match=r"bad.json: disturbances\[0\].amplitude: 3 is outside"):
        PumaTrackingEnv(scenario=str(bad))
    env = PumaTrackingEnv()
    env.reset(seed=0)
    env.step(np.zeros(N_JOINTS))
    state = env.plant.state_vector().copy()
    with pytest.raises(ValueError, match="outside"):
        env.reset(seed=1, options={"scenario": str(bad)})
    assert env.scenario.name == "paper-tracking"
    np.testing.assert_array_equal(env.plant.state_vector(), state)
    env.step(np.zeros(N_JOINTS))  # the episode goes on
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ValueError, match="cannot read a scenario"):
        resolve_scenario(str(tmp_path / "broken.json"))


def test_scenario_file_written_by_hand_runs(tmp_path: Path) -> None:
    """A hand-written JSON file works through gym.make(scenario=path) and reset(options=...)."""
    path = tmp_path / "mine.json"
    path.write_text(
        json.dumps(
            {
                "name": "mine",
                "duration": 0.3,
                "reference": {"kind": "point_to_point", "target": 0.2, "move_duration": 0.2},
                "disturbances": [
                    {"kind": "torque_step", "start": 0.1, "duration": 0.05, "amplitude": [1, 1, 1, 0, 0, 0]}
                ],
                "mismatch": [{"kind": "payload", "mass": {"uniform": [0.5, 1.0]}}],
            }
        )
    )
    env = gym.make("PumaTrackingOuterLoop-v0", scenario=str(path))
    _, info = env.reset(seed=0)
    assert info["scenario"] == "mine"
    assert 0.5 <= info["schedule"]["mismatch"][0]["mass"] <= 1.0
    steps = 0
    while True:
        _, _, terminated, truncated, _ = env.step(np.zeros(N_JOINTS))
        steps += 1
        if terminated or truncated:
            break
    assert steps == 300 and truncated
    _, info = env.reset(options={"scenario": "paper-tracking"})
    assert info["scenario"] == "paper-tracking"
    env.close()


def _pd_policy(omega: float, layout: dict[str, slice]):
    def act(obs: np.ndarray) -> np.ndarray:
        e = obs[layout["q_ref"]] - obs[layout["q"]]
        ed = obs[layout["qd_ref"]] - obs[layout["qd"]]
        return obs[layout["qdd_ref"]] + 2 * omega * ed + omega**2 * e

    return act


@pytest.mark.parametrize("name", ["robustness", "train", "generalization"])
def test_two_policies_see_the_same_schedule(name: str) -> None:
    """Different policies on the same (scenario, seed) get identical realized schedules and disturbance torques."""
    records = []
    for omega in (20.0, 60.0):
        env = gym.make("PumaTrackingOuterLoop-v0", scenario=name)
        obs, info = env.reset(seed=1000)
        policy = _pd_policy(omega, env.unwrapped.obs_slices)
        torques = []
        for _ in range(500):
            obs, _, terminated, _, step_info = env.step(policy(obs))
            torques.append(step_info["disturbance_torque"].copy())
            assert not terminated
        records.append((info["schedule"], info["episode_digest"], np.array(torques)))
        env.close()
    (summary_a, digest_a, torques_a), (summary_b, digest_b, torques_b) = records
    assert summary_a == summary_b and digest_a == digest_b
    np.testing.assert_array_equal(torques_a, torques_b)


def test_identical_open_loop_actions_give_bit_identical_trajectories_under_disturbance(
    rng: np.random.Generator,
) -> None:
    """With noise, payload, friction and torque disturbances, two instances replay open-loop actions bit for bit."""
    hold = puma_envs.RigidBodyModel().gravity_torque(np.zeros(N_JOINTS))
    actions = [hold + rng.uniform(-1, 1, N_JOINTS) * [2, 2, 1, 5e-3, 5e-3, 1e-3] for _ in range(400)]
    traces = []
    for _ in range(2):
        env = gym.make("PumaTrackingRobustness-v0", torque_limits=None)
        obs, _ = env.reset(seed=1003)
        trace = [obs]
        for a in actions:
            obs, reward, *_ = env.step(a)
            trace.extend([obs, np.array([reward]), env.unwrapped.plant.state_vector().copy()])
        traces.append(np.concatenate(trace))
        env.close()
    np.testing.assert_array_equal(traces[0], traces[1])


def test_schedule_is_identical_in_another_process() -> None:
    """(scenario, seed) gives the same episode digest in a fresh Python process."""
    code = (
        "import numpy as np; from puma_envs.scenario import SCENARIOS;"
        "print(SCENARIOS['robustness'].sample(np.random.default_rng(1005), 1e-3).digest)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    here = SCENARIOS["robustness"].sample(np.random.default_rng(1005), 1e-3).digest
    assert out.strip().splitlines()[-1] == here


def test_different_seeds_give_different_realizations_inside_the_ranges() -> None:
    """Across seeds the robustness draws vary, and each stays inside its stated range."""
    masses, factors, starts, viscous = [], [], [], []
    for seed in range(20):
        realized = SCENARIOS["robustness"].sample(np.random.default_rng(seed), 1e-3).realized
        payload, scale, friction = realized["mismatch"]
        masses.append(payload["mass"])
        factors.extend(scale["factor"])
        viscous.append(friction["viscous"])
        starts.append(realized["disturbances"][0]["start"])
    assert min(masses) >= 0.0 and max(masses) <= 5.0 and len(set(masses)) == 20
    assert min(factors) >= 0.7 and max(factors) <= 1.3 and len(set(factors)) == 20 * N_JOINTS
    assert min(starts) >= 0.2 and max(starts) <= 1.5
    viscous = np.array(viscous)
    assert np.all(viscous >= 0.0) and np.all(viscous <= np.array([5.0, 5.0, 2.0, 0.05, 0.05, 0.02]))
    digests = {SCENARIOS["robustness"].sample(np.random.default_rng(s), 1e-3).digest for s in range(20)}
    assert len(digests) == 20


def test_random_point_to_point_targets_stay_within_the_joint_limits() -> None:
    """Random moves cover the episode, chain end to start, and keep targets within the set fraction of the limits."""
    spec = RandomPointToPointSpec(target_fraction=0.6)
    for seed in range(10):
        ref = spec.draw(np.random.default_rng(seed), 4.0)
        # Covered from the start: the first move leaves at t = 0, and moves of at most 2.5 s
        # (move + dwell) need at least two to reach 4 s.
        assert ref.segments[0].t_start == 0.0 and len(ref.segments) >= 2
        t_end = ref.segments[-1].t_start
        assert t_end < 4.0
        for prev, nxt in pairwise(ref.segments):
            assert prev.target == nxt.start and nxt.t_start >= prev.t_start + prev.move_duration - 1e-12
        q, _, _ = ref.sample(np.linspace(0, 4.0, 4001))
        assert np.all(q >= 0.6 * np.asarray(JOINT_LOWER) - 1e-12)
        assert np.all(q <= 0.6 * np.asarray(JOINT_UPPER) + 1e-12)


@pytest.mark.parametrize(
    "spec", [RandomPointToPointSpec(), MultiSineSpec(offset=(0.2,) * N_JOINTS)], ids=["waypoints", "multisine"]
)
def test_random_references_have_consistent_derivatives_and_start_at_rest(spec: object) -> None:
    """qd and qdd are the time derivatives of q, and the reference starts at rest."""
    ref = spec.draw(np.random.default_rng(3), 4.0)
    t = np.linspace(0.01, 3.9, 500)
    h = 1e-6
    q_p, qd_p, _ = ref.sample(t + h)
    q_m, qd_m, _ = ref.sample(t - h)
    _, qd, qdd = ref.sample(t)
    np.testing.assert_allclose((q_p - q_m) / (2 * h), qd, atol=1e-5)
    np.testing.assert_allclose((qd_p - qd_m) / (2 * h), qdd, atol=2e-3)
    _, qd0, qdd0 = ref.sample(np.zeros(1))
    np.testing.assert_allclose(qd0, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd0, 0.0, atol=1e-12)


def test_multisine_must_fit_the_joint_limits() -> None:
    """A multi-sine whose reach exceeds a joint limit is rejected, naming the joint."""
    raw = {"kind": "multisine", "offset": [0, 0, 0, 0, 1.5, 0], "amplitude": 0.1, "frequencies": [0.5, 1.0]}
    with pytest.raises(ScenarioError, match=r"reference.offset\[4\]: the reference can reach \[1.1, 1.9\] rad"):
        Scenario.from_json({"name": "x", "duration": 1.0, "reference": raw})


def test_command_line_lists_shows_and_validates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """python -m puma_envs lists scenarios, prints a realized schedule, and rejects a bad file with exit code 2."""
    from puma_envs.__main__ import main

    assert main(["list"]) == 0
    assert "paper-output-disturbance" in capsys.readouterr().out
    assert main(["show", "robustness", "--seed", "1005"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["digest"] == SCENARIOS["robustness"].sample(np.random.default_rng(1005), 1e-3).digest
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_mutate("duration", 0)))
    assert main(["validate", str(bad)]) == 2
    assert "duration: 0 is outside the allowed range" in capsys.readouterr().err


def test_scenario_built_in_code_is_normalized_like_its_file() -> None:
    """A one-value factor and an int duration give the same scenario, hash and episodes as the JSON form."""
    from puma_envs.mismatch import ScaleInertia
    from puma_envs.scenario import PAPER_REFERENCE

    short = Scenario("code", PAPER_REFERENCE, 2, mismatch=(ScaleInertia(factor=(1.3,)),))
    again = Scenario.from_json(json.loads(json.dumps(short.to_json())))
    assert short == again and short.hash == again.hash
    assert short.mismatch[0].factor == (1.3,) * N_JOINTS
    env = PumaTrackingEnv()
    env.reset(seed=0, options={"scenario": short})
    env.reset(seed=0)  # the switched scenario keeps working
    assert env.episode.plant != env.nominal_model.arm


def test_output_steps_may_not_add_up_beyond_one_step_range() -> None:
    """Stacked output steps whose total exceeds 1 rad on a joint are rejected, naming the joint and the total."""
    raw = _base()
    raw["disturbances"] = [{"kind": "output_step", "start": t, "amplitude": 0.4} for t in (0.1, 0.2, 0.3)]
    with pytest.raises(ScenarioError, match=r"output steps may add up to 1.2 rad on joint 1; allowed total \[-1, 1\]"):
        Scenario.from_json(raw)


def test_an_event_at_the_episode_end_is_rejected_not_dropped() -> None:
    """An impulse starting exactly when the episode ends would never act: it is an error."""
    raw = _base()
    raw["disturbances"] = [{"kind": "torque_impulse", "start": 2.0, "amplitude": 0.01}]
    with pytest.raises(ScenarioError, match=r"disturbances\[0\].start: may reach 2 s, outside the episode \[0, 2\)"):
        Scenario.from_json(raw)


def test_schedule_handed_out_in_info_is_read_only() -> None:
    """info['disturbance_torque'] cannot be edited into the schedule other policies will see."""
    env = gym.make("PumaTrackingRobustness-v0")
    env.reset(seed=1000)
    _, _, _, _, info = env.step(np.zeros(N_JOINTS))
    with pytest.raises(ValueError, match="read-only"):
        info["disturbance_torque"][0] = 1e3
    env.close()


def test_each_suite_declares_its_roles_and_the_reports_read_them() -> None:
    """The held-out, realistic and profiled suites of the pages are the registry's flags, not lists of their own."""
    from baselines.bench.pages import HELD_OUT, PROFILE_SUITES, REALISTIC_SUITES
    from puma_envs.scenario import Suite

    assert all(isinstance(s, Suite) and s.name == n and s.pairs and s.purpose for n, s in EVALUATION_SUITES.items())
    assert HELD_OUT == ("robustness", "generalization", "robustness-realistic", "generalization-realistic")
    assert set(REALISTIC_SUITES) == {n for n in HELD_OUT if "realistic" in n}
    assert set(PROFILE_SUITES) == {n for n in HELD_OUT if n.startswith("robustness")}
    # Held out from training: no evaluation seed of a held-out suite is a training seed (below 1000).
    assert all(seed >= 1000 for n in HELD_OUT for _, seed in EVALUATION_SUITES[n].pairs)
