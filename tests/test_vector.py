"""The native vector env: arm i is, bit for bit, a single env with the same seed and actions."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from puma_envs.disturbance import PayloadPickup
from puma_envs.env import OBSERVATION_EXTRAS, PumaTrackingEnv
from puma_envs.scenario import PAPER_REFERENCE, Scenario
from puma_envs.spec import Uniform
from puma_envs.vector import MAX_NUM_ENVS, PumaTrackingVectorEnv
from tests.golden_traces import CASES, GOLDEN, STEPS
from tests.golden_traces import _actions as golden_actions

TORQUE_SCALE = np.array([5.0, 40.0, 5.0, 0.05, 0.05, 0.005])


def _actions(
    env_id: str, rng: np.random.Generator, n: int, scale: float, drift: float = 0.0, high: Any = None
) -> np.ndarray:
    """Random actions of ``scale`` times moderate sizes, plus a constant push of arm i by drift * i / n of the box."""
    base = np.full(6, 30.0) if "OuterLoop" in env_id else TORQUE_SCALE
    actions = rng.uniform(-1.0, 1.0, (n, 6)) * base * scale
    if drift:
        actions = np.clip(actions + drift * np.arange(n)[:, None] / n * high, -high, high)
    return actions.astype(np.float32)


def _same(actual: Any, expected: Any, where: str) -> None:
    """Equal bit for bit (arrays by their bytes, so even the sign of a zero counts)."""
    a, e = np.asarray(actual), np.asarray(expected)
    assert a.dtype == e.dtype and a.shape == e.shape, f"{where}: {a.dtype}{a.shape} != {e.dtype}{e.shape}"
    if a.dtype == object:
        assert a.tolist() == e.tolist(), where
    else:
        assert a.tobytes() == e.tobytes(), f"{where}: max |difference| {np.max(np.abs(a - e)):.3g}"


def _check_info(vector_info: dict[str, Any], arm: int, info: dict[str, Any], where: str) -> None:
    """Arm ``arm``'s slice of a batched info equals the single env's info (traces zero-padded)."""
    for key, value in info.items():
        assert vector_info[f"_{key}"][arm], f"{where}: mask of {key!r} not set"
        if isinstance(value, dict):
            _check_info(vector_info[key], arm, value, f"{where}/{key}")
        else:
            _same(vector_info[key][arm], value, f"{where}/{key}")
    for key in vector_info:
        if not key.startswith("_") and key not in info and key != "trace":  # traces: _check_trace
            assert not vector_info[f"_{key}"][arm], f"{where}: arm has no {key!r} but its mask is set"


def _check_trace(vector_trace: dict[str, Any], arm: int, trace: dict[str, np.ndarray], where: str) -> None:
    for key, value in trace.items():
        row = vector_trace[key][arm]
        _same(row[: len(value)], value, f"{where}/trace/{key}")
        assert not np.any(row[len(value) :]), f"{where}/trace/{key}: padding is not zero"


def run_against_single_envs(
    env_id: str, n: int, steps: int, seed: int, scale: float, drift: float = 0.0, **kwargs: Any
) -> tuple[int, int]:
    """Step a vector env and n single envs (autoreset by hand, next-step) with the same actions; compare every output.

    Returns:
        (terminations, truncations) seen, so a test can require both kinds.
    """
    vector = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(n)]
    rng = np.random.default_rng(seed)
    counts = [0, 0]
    try:
        obs, infos = vector.reset(seed=seed)
        for arm, env in enumerate(singles):
            single_obs, info = env.reset(seed=seed + arm)
            _same(obs[arm], single_obs, f"reset obs of arm {arm}")
            _check_info(infos, arm, info, f"reset info of arm {arm}")
        ended = np.zeros(n, dtype=bool)
        for t in range(steps):
            actions = _actions(env_id, rng, n, scale, drift, vector.single_action_space.high)
            obs, rewards, terminated, truncated, infos = vector.step(actions)
            for arm, env in enumerate(singles):
                where = f"step {t}, arm {arm}"
                if ended[arm]:
                    single_obs, info = env.reset()
                    reward, term, trunc = 0.0, False, False
                else:
                    single_obs, reward, term, trunc, info = env.step(actions[arm])
                    counts[0] += term
                    counts[1] += trunc
                _same(obs[arm], single_obs, f"{where}: observation")
                _same(rewards[arm], np.float64(reward), f"{where}: reward")
                assert (terminated[arm], truncated[arm]) == (term, trunc), where
                trace = info.pop("trace", None)
                _check_info(infos, arm, info, where)
                if trace is not None:
                    _check_trace(infos["trace"], arm, trace, where)
                ended[arm] = term or trunc
    finally:
        vector.close()
        for env in singles:
            env.close()
    return counts[0], counts[1]


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_case_is_bit_identical_in_the_vector_env(name: str) -> None:
    """Arm 0 of a 3-arm vector env reproduces the recorded golden trace of its case bit for bit."""
    env_id, scenario, seed, repeat = CASES[name]
    vector = gym.make_vec(
        env_id,
        num_envs=3,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        action_repeat=repeat,
        observation_extras=OBSERVATION_EXTRAS,
    )
    single = gym.make(env_id, scenario=scenario)
    obs, _ = vector.reset(seed=seed)
    rows = [np.append(obs[0], 0.0)]
    others = np.random.default_rng(1).uniform(-1.0, 1.0, (STEPS, 2, 6)) * TORQUE_SCALE * 0.1
    for action, other in zip(golden_actions(single, STEPS), others, strict=True):
        obs, reward, terminated, truncated, _ = vector.step(np.vstack([action, other]))
        rows.append(np.append(obs[0], reward[0]))
        if terminated[0] or truncated[0]:
            break
    vector.close()
    single.close()
    expected = np.load(GOLDEN)[name]
    actual = np.array(rows)
    assert actual.shape == expected.shape
    assert actual.tobytes() == expected.tobytes()


@pytest.mark.parametrize(
    ("env_id", "scenario", "repeat", "steps"),
    [
        ("PumaTracking-v0", "robustness", 1, 800),
        ("PumaTrackingOuterLoop-v0", "train", 1, 400),
        ("PumaTracking-v0", "train", 7, 250),
        ("PumaTrackingOuterLoop-v0", "robustness-realistic", 3, 250),
    ],
)
def test_randomized_arms_with_mixed_terminations_match_single_envs(
    env_id: str, scenario: str, repeat: int, steps: int
) -> None:
    """Randomized scenarios whose arms diverge at different times and autoreset: every output is the single env's."""
    terminations, _ = run_against_single_envs(
        env_id,
        4,
        steps,
        seed=11,
        scale=1.0,
        drift=1.0,
        scenario=scenario,
        action_repeat=repeat,
        observation_extras=OBSERVATION_EXTRAS,
    )
    assert terminations >= 2, "the actions were meant to make some arms diverge"


@pytest.mark.parametrize(("seed", "reward"), [(5, "cost"), (6, "kernel")])
def test_arms_ended_by_terminate_error_match_single_envs(seed: int, reward: str) -> None:
    """terminate_error ends arms at different periods; under either reward (the kernel's math.exp per arm)
    every output, the reason included, is the single env's."""
    terminations, _ = run_against_single_envs(
        "PumaTrackingOuterLoop-v0",
        4,
        120,
        seed=seed,
        scale=0.3,
        scenario="train",
        action_repeat=5,
        observation_extras=OBSERVATION_EXTRAS,
        terminate_error=0.1,
        reward=reward,
    )
    assert terminations >= 2, "the threshold was meant to end some arms"


def test_unsaturated_substepped_arms_with_velocity_cost_payloads_and_no_preview_match_single_envs() -> None:
    """torque_limits=None, 2 substeps, a velocity weight, no preview, payloads, action_repeat 7 and divergences."""
    terminations, _ = run_against_single_envs(
        "PumaTrackingOuterLoop-v0",
        4,
        300,
        seed=4,
        scale=1.0,
        drift=0.05,
        scenario=_payload_scenario(),
        action_repeat=7,
        torque_limits=None,
        substeps=2,
        reward_weights={"velocity": 0.3},
        preview_steps=(),
        observation_extras=OBSERVATION_EXTRAS,
    )
    assert terminations >= 1


def test_truncations_and_next_step_autoreset_match_single_envs() -> None:
    """Episodes that end by time (short control period count) autoreset on the next step, as single envs."""
    _, truncations = run_against_single_envs(
        "PumaTracking-v0",
        3,
        320,
        seed=5,
        scale=0.05,
        scenario="paper-tracking",
        action_repeat=13,
        reward_weights={"velocity": 0.1},
    )
    assert truncations >= 3


def _payload_scenario() -> Scenario:
    """0.4 s of the paper move; each episode picks up 1-3 kg at a random time."""
    pickup = PayloadPickup(mass=Uniform(1.0, 3.0), start=Uniform(0.05, 0.3))
    return Scenario("vector-payload", PAPER_REFERENCE, 0.4, disturbances=(pickup,))


def test_payload_pickups_at_different_times_match_single_envs() -> None:
    """Arms that pick up payloads at their own times, then autoreset and pick up again, equal their single envs."""
    run_against_single_envs("PumaTrackingOuterLoop-v0", 3, 900, seed=2, scale=0.2, scenario=_payload_scenario())


def test_payload_pickup_in_one_arm_leaves_the_others_untouched() -> None:
    """Changing arm 1's seed (its pickup time and mass) changes arm 1 only: arms 0 and 2 keep every bit."""
    runs = []
    for seeds in ([1, 2, 3], [1, 77, 3]):
        vector = PumaTrackingVectorEnv(3, scenario=_payload_scenario())
        obs, _ = vector.reset(seed=seeds)
        hold = np.array([vector.envs[i].nominal_model.gravity_torque(obs[i, :6]) for i in range(3)])
        rows = [vector.step(hold)[0] for _ in range(350)]
        vector.close()
        runs.append(np.array(rows))
    assert runs[0][:, [0, 2]].tobytes() == runs[1][:, [0, 2]].tobytes()
    assert not np.array_equal(runs[0][:, 1], runs[1][:, 1])


def test_reset_seeds_each_arm_as_sync_vector_env_does() -> None:
    """reset(seed=s), a seed list and step infos give the observations and infos SyncVectorEnv gives, key by key."""
    kwargs = {"scenario": "robustness", "observation_extras": OBSERVATION_EXTRAS}
    sync = gym.make_vec("PumaTracking-v0", num_envs=3, vectorization_mode="sync", **kwargs)
    native = gym.make_vec("PumaTracking-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    for seed in (4, [9, None, 12]):
        expected, expected_info = sync.reset(seed=seed)
        actual, actual_info = native.reset(seed=seed)
        if seed == 4:
            _same(actual, expected, "reset observations")
        else:
            _same(actual[[0, 2]], expected[[0, 2]], "seeded arms")
        assert actual_info.keys() == expected_info.keys()
        for key in ("scenario", "scenario_hash", "_episode_digest"):
            _same(actual_info[key], expected_info[key], key)
    expected, _ = sync.reset(seed=4)
    actual, _ = native.reset(seed=4)
    for _ in range(20):
        actions = _actions("PumaTracking-v0", rng, 3, 1.0)
        results = sync.step(actions), native.step(actions)
        _same(results[1][0], results[0][0], "observations")
        _same(results[1][1], results[0][1], "rewards")
        assert results[1][4].keys() == results[0][4].keys()
        for key, value in results[0][4].items():
            if isinstance(value, dict):
                assert value.keys() == results[1][4][key].keys()
                for name, nested in value.items():
                    _same(results[1][4][key][name], nested, f"{key}/{name}")
            else:
                _same(results[1][4][key], value, key)
        # Masks are arrays of their own, as SyncVectorEnv's: merging code may write to them.
        masks = [v for k, v in results[1][4].items() if k.startswith("_")]
        assert len({id(m) for m in masks}) == len(masks) and all(m.flags.writeable for m in masks)
    sync.close()
    native.close()


def test_reset_mask_resets_only_the_marked_arms() -> None:
    """options["reset_mask"] starts new episodes in the marked arms; the others go on as if nothing happened."""
    vector = PumaTrackingVectorEnv(3, scenario="train")
    reference = PumaTrackingVectorEnv(3, scenario="train")
    obs, _ = vector.reset(seed=0)
    reference.reset(seed=0)
    hold = np.array([vector.envs[i].nominal_model.gravity_torque(obs[i, :6]) for i in range(3)])
    for _ in range(30):
        vector.step(hold)
        reference.step(hold)
    fresh, info = vector.reset(seed=[None, 50, None], options={"reset_mask": np.array([False, True, False])})
    assert info["_schedule"].tolist() == [False, True, False]
    single = PumaTrackingEnv(scenario="train")
    _same(fresh[1], single.reset(seed=50)[0], "the reset arm")
    for _ in range(30):
        a, b = vector.step(hold)[0], reference.step(hold)[0]
        _same(a[[0, 2]], b[[0, 2]], "arms not reset")
    for env in (vector, reference, single):
        env.close()


def test_reset_mask_on_an_arm_waiting_for_its_autoreset_cancels_it() -> None:
    """An arm whose episode ended and that is reset by reset_mask steps normally next, without a second reset."""
    vector = PumaTrackingVectorEnv(2, action_repeat=500)
    obs, _ = vector.reset(seed=0)
    hold = np.array([env.nominal_model.gravity_torque(o[:6]) for env, o in zip(vector.envs, obs, strict=True)])
    for _ in range(4):  # 2000 periods: both episodes end
        *_, truncated, _ = vector.step(hold)
    assert truncated.all()
    vector.reset(seed=[7, None], options={"reset_mask": np.array([True, False])})
    _, reward, _, _, info = vector.step(hold)
    assert reward[0] != 0.0  # arm 0 stepped its new episode
    assert reward[1] == 0.0 and info["_schedule"].tolist() == [False, True]  # arm 1 took its pending autoreset
    vector.close()


def test_an_arm_with_an_inner_loop_is_refused() -> None:
    """An arm given an inner loop (a residual's law) makes reset raise, naming the arm, instead of ignoring the law."""
    from controllers.residual import attach_residual

    vector = PumaTrackingVectorEnv(2, action_mode="outer_loop")
    vector.reset(seed=0)
    attach_residual(vector.envs[1], "ctc")
    with pytest.raises(ValueError, match="arm 1 has an inner loop"):
        vector.reset(seed=0)
    vector.close()


@pytest.mark.parametrize("env_id", sorted(puma_envs.ENV_IDS))
def test_every_registered_id_builds_its_native_vector_env(env_id: str) -> None:
    """gym.make_vec picks the native vector env for every id; its spaces batch the single env's spaces."""
    vector = gym.make_vec(env_id, num_envs=2)
    single = gym.make(env_id)
    assert isinstance(vector.unwrapped, PumaTrackingVectorEnv)
    assert vector.single_observation_space == single.observation_space
    assert vector.single_action_space == single.action_space
    assert vector.observation_space.shape == (2, *single.observation_space.shape)
    assert vector.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    vector.close()
    single.close()


def test_pickled_vector_env_is_a_fresh_copy_that_steps_identically() -> None:
    """A pickled vector env is rebuilt from its arguments and gives the same steps from the same seed."""
    original = PumaTrackingVectorEnv(2, action_mode="outer_loop", scenario="robustness")
    copy = pickle.loads(pickle.dumps(original))
    outputs = []
    for env in (original, copy):
        env.reset(seed=3)
        outputs.append([env.step(np.full((2, 6), 1.5))[0] for _ in range(10)])
        env.close()
    _same(np.array(outputs[1]), np.array(outputs[0]), "pickled copy")


def test_rgb_array_renders_one_frame_per_arm() -> None:
    """render_mode='rgb_array' returns a tuple of one (360, 480, 3) uint8 frame per arm."""
    vector = gym.make_vec("PumaTracking-v0", num_envs=2, render_mode="rgb_array")
    vector.reset(seed=0)
    frames = vector.render()
    assert len(frames) == 2 and all(f.shape == (360, 480, 3) and f.dtype == np.uint8 for f in frames)
    vector.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs must be an integer"),
        ({"num_envs": MAX_NUM_ENVS + 1}, "num_envs must be an integer"),
        ({"num_envs": 2.0}, "num_envs must be an integer"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode of a vector env"),
        ({"num_envs": 2, "action_mode": "joint"}, "action_mode must be one of"),
    ],
)
def test_bad_construction_raises_a_value_error_naming_what_is_allowed(kwargs: dict[str, Any], match: str) -> None:
    """Bad constructor arguments raise ValueError saying what is allowed."""
    with pytest.raises(ValueError, match=match):
        PumaTrackingVectorEnv(**kwargs)


def test_bad_calls_raise_and_change_nothing() -> None:
    """Bad actions, seeds and reset masks raise ValueError, and the arms then step exactly as without the bad call."""
    vector, reference = PumaTrackingVectorEnv(2), PumaTrackingVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vector.step(np.zeros((2, 6)))
    obs, _ = vector.reset(seed=0)
    reference.reset(seed=0)
    hold = np.array([vector.envs[i].nominal_model.gravity_torque(obs[i, :6]) for i in range(2)])
    vector.step(hold)
    reference.step(hold)
    nan = hold.copy()
    nan[1, 3] = np.nan
    for bad, match in (
        (np.zeros((3, 6)), "shape"),
        (nan, r"finite; arm\(s\) \[1\]"),
        (np.array([["a"] * 6] * 2), "real numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            vector.step(bad)
    for seed, options in ((["x", 1], None), ([1, 2, 3], None), (None, {"reset_mask": np.array([1, 0])})):
        with pytest.raises(ValueError, match=r"seed|reset_mask"):
            vector.reset(seed=seed, options=options)
    with pytest.raises(ValueError, match="reset_mask"):
        vector.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    for _ in range(5):
        _same(vector.step(hold)[0], reference.step(hold)[0], "after the bad calls")
    vector.close()
    reference.close()


def test_a_scenario_option_switches_every_arm_and_longer_episodes_fit() -> None:
    """reset(options={"scenario": ...}) to a longer scenario gives every arm the single env's episode of it."""
    vector = PumaTrackingVectorEnv(2)
    single = PumaTrackingEnv()
    vector.reset(seed=3)
    obs, info = vector.reset(seed=3, options={"scenario": "generalization"})
    expected, expected_info = single.reset(seed=4, options={"scenario": "generalization"})
    _same(obs[1], expected, "arm 1 after the switch")
    assert info["scenario"][1] == "generalization" and info["episode_digest"][1] == expected_info["episode_digest"]
    hold = np.array([env.nominal_model.gravity_torque(o[:6]) for env, o in zip(vector.envs, obs, strict=True)])
    for _ in range(2500):  # past paper-tracking's 2000 periods: the tables grew
        result = vector.step(hold)
        single_result = single.step(hold[1])
        _same(result[0][1], single_result[0], "arm 1")
    vector.close()
    single.close()


def test_gymnasium_vector_wrappers_work_on_the_native_env() -> None:
    """Gymnasium's RecordEpisodeStatistics counts each arm's episodes and returns, next-step autoreset included."""
    vector = gym.wrappers.vector.RecordEpisodeStatistics(gym.make_vec("PumaTracking-v0", num_envs=2, action_repeat=50))
    obs, _ = vector.reset(seed=0)
    hold = np.array(
        [env.nominal_model.gravity_torque(o[:6]) for env, o in zip(vector.unwrapped.envs, obs, strict=True)]
    )
    total = np.zeros(2)
    finished = []
    for _ in range(41):  # 2000 periods / 50 = 40 steps, then the reset step
        obs, reward, _, _, info = vector.step(hold)
        total += reward
        if "episode" in info:
            finished.append((info["_episode"].copy(), info["episode"]["r"].copy(), info["episode"]["l"].copy()))
    assert len(finished) == 1 and finished[0][0].all()
    np.testing.assert_allclose(finished[0][1], total, rtol=1e-6)
    assert finished[0][2].tolist() == [40, 40]
    vector.close()
