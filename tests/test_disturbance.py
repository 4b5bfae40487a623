"""Each disturbance and mismatch has its predicted physical effect on the plant."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from puma_envs.constants import (
    GRAVITY,
    N_JOINTS,
    PAPER_OUTPUT_STEP,
    PAPER_OUTPUT_STEP_TIME,
    PAYLOAD_OFFSET,
    REALISTIC_GEAR_RATIO,
    REALISTIC_VISCOUS_FRICTION,
)
from puma_envs.disturbance import (
    OutputStep,
    PayloadPickup,
    Schedule,
    SensorNoise,
    TorqueImpulse,
    TorqueNoise,
    TorqueSine,
    TorqueStep,
    disturbance_from_json,
)
from puma_envs.env import PumaTrackingEnv
from puma_envs.identification import identify_base_parameters
from puma_envs.mismatch import Friction, Payload, RealisticArm, RotorInertia, ScaleInertia
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.plant import BulletPlant
from puma_envs.scenario import PAPER_REFERENCE, Scenario
from puma_envs.spec import ScenarioError, Uniform

DT = 1e-3


def _scenario(disturbances: tuple = (), mismatch: tuple = (), duration: float = 0.5) -> Scenario:
    return Scenario("test", PAPER_REFERENCE, duration, disturbances=disturbances, mismatch=mismatch)


def _env(scenario: Scenario, **kwargs: object) -> PumaTrackingEnv:
    env = PumaTrackingEnv(scenario=scenario, torque_limits=None, **kwargs)
    env.reset(seed=0)
    return env


def _open_loop_actions(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    hold = RigidBodyModel().gravity_torque(np.zeros(N_JOINTS))
    return [hold + rng.uniform(-1, 1, N_JOINTS) * [2.0, 2.0, 1.0, 5e-3, 5e-3, 1e-3] for _ in range(n)]


def _rollout(env: PumaTrackingEnv, actions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """(true states, observations, infos) over the actions."""
    states, observations, infos = [], [], []
    for a in actions:
        obs, _, terminated, _, info = env.step(a)
        states.append(env.plant.state_vector().copy())
        observations.append(obs)
        infos.append(info)
        assert not terminated
    return np.array(states), np.array(observations), infos


def test_torque_step_changes_acceleration_by_inverse_inertia_times_d() -> None:
    """An input torque step d changes the joint acceleration by (A(q) + Ia)^-1 d."""
    d = np.array([3.0, -4.0, 1.5, 0.02, -0.01, 0.005])
    base, stepped = _env(_scenario()), _env(_scenario(disturbances=(TorqueStep(amplitude=tuple(d)),)))
    q0 = base.plant.joint_state()[0].copy()
    action = base.nominal_model.gravity_torque(q0)
    accelerations = []
    for env in (base, stepped):
        qd0 = env.plant.joint_state()[1].copy()
        env.step(action)
        accelerations.append((env.plant.joint_state()[1] - qd0) / DT)
    expected = np.linalg.solve(base.nominal_model.mass_matrix(q0), d)
    np.testing.assert_allclose(accelerations[1] - accelerations[0], expected, rtol=1e-7, atol=1e-9)


def test_torque_impulse_changes_speed_by_inverse_inertia_times_impulse() -> None:
    """An angular impulse J delivered in one control step changes qd by (A(q) + Ia)^-1 J."""
    impulse = np.array([0.01, 0.02, -0.005, 1e-4, 1e-4, -1e-5])
    base = _env(_scenario())
    kicked = _env(_scenario(disturbances=(TorqueImpulse(amplitude=tuple(impulse)),)))
    q0 = base.plant.joint_state()[0].copy()
    action = base.nominal_model.gravity_torque(q0)
    for env in (base, kicked):
        env.step(action)
    delta = kicked.plant.joint_state()[1] - base.plant.joint_state()[1]
    np.testing.assert_allclose(delta, np.linalg.solve(base.nominal_model.mass_matrix(q0), impulse), rtol=1e-7)


def test_output_step_moves_measurement_and_output_but_not_the_true_state(rng: np.random.Generator) -> None:
    """The paper's +0.2 rad output step shifts measured q and y - q_ref from 0.3 s on; q itself is bit-identical."""
    actions = _open_loop_actions(rng, 500)
    step = OutputStep(amplitude=(PAPER_OUTPUT_STEP,) * N_JOINTS, start=PAPER_OUTPUT_STEP_TIME)
    runs = [_rollout(_env(_scenario(disturbances=d)), actions) for d in ((), (step,))]
    (states_a, obs_a, info_a), (states_b, obs_b, info_b) = runs
    np.testing.assert_array_equal(states_a, states_b)
    shift = obs_b[:, :N_JOINTS] - obs_a[:, :N_JOINTS]
    after = np.arange(1, 501) * DT >= PAPER_OUTPUT_STEP_TIME - 1e-12
    np.testing.assert_array_equal(shift[~after], 0.0)
    np.testing.assert_allclose(shift[after], PAPER_OUTPUT_STEP, atol=1e-12)
    error_shift = np.array([b["error"] - a["error"] for a, b in zip(info_a, info_b, strict=True)])
    np.testing.assert_allclose(error_shift[after], PAPER_OUTPUT_STEP, atol=1e-12)
    true_errors = [np.array_equal(a["true_error"], b["true_error"]) for a, b in zip(info_a, info_b, strict=True)]
    assert all(true_errors)


def test_sensor_noise_corrupts_only_the_measurement(rng: np.random.Generator) -> None:
    """Sensor noise has the specified spread on measured q and qd, and leaves q and y untouched."""
    actions = _open_loop_actions(rng, 500)
    noise = SensorNoise(position_std=(1e-3,) * N_JOINTS, velocity_std=(2e-2,) * N_JOINTS)
    (states_a, _, info_a), (states_b, obs_b, info_b) = (
        _rollout(_env(_scenario(disturbances=d)), actions) for d in ((), (noise,))
    )
    np.testing.assert_array_equal(states_a, states_b)
    np.testing.assert_array_equal([i["error"] for i in info_a], [i["error"] for i in info_b])
    measured_minus_true = obs_b[:, : 2 * N_JOINTS] - states_b
    np.testing.assert_allclose(np.std(measured_minus_true[:, :N_JOINTS]), 1e-3, rtol=0.1)
    np.testing.assert_allclose(np.std(measured_minus_true[:, N_JOINTS:]), 2e-2, rtol=0.1)


def test_torque_sine_and_band_limited_noise_have_their_specified_shape(rng: np.random.Generator) -> None:
    """The sine follows A sin(2 pi f (t - t0) + phase); the noise has the set std and first-order correlation."""
    schedule = Schedule(control_dt=DT, n_steps=20_000)
    TorqueSine(amplitude=(2.0,) * N_JOINTS, frequency=5.0, phase=0.3, start=0.1, duration=0.5).realize(schedule, rng)
    t = np.arange(20_000) * DT
    inside = (t >= 0.1 - 1e-12) & (t < 0.6 - 1e-12)
    expected = np.where(inside, 2.0 * np.sin(2 * np.pi * 5.0 * (t - 0.1) + 0.3), 0.0)
    np.testing.assert_allclose(schedule.input_torque[:, 0], expected, atol=1e-12)

    noisy = Schedule(control_dt=DT, n_steps=20_000)
    TorqueNoise(amplitude=(0.5,) * N_JOINTS, bandwidth=10.0).realize(noisy, rng)
    x = noisy.input_torque
    np.testing.assert_allclose(np.std(x, axis=0), 0.5, rtol=0.15)
    lag1 = np.mean(x[1:] * x[:-1], axis=0) / np.var(x, axis=0)
    np.testing.assert_allclose(lag1, np.exp(-2 * np.pi * 10.0 * DT), atol=0.02)


def _payload_gravity_change(q: np.ndarray, mass: float, offset: float) -> np.ndarray:
    """J_p(q)^T (0, 0, m g) from pinocchio kinematics: the torque holding a point mass at the tool."""
    model = RigidBodyModel().pinocchio_model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jac = pin.getJointJacobian(model, data, N_JOINTS, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    r = data.oMi[N_JOINTS].rotation @ np.array([0.0, 0.0, offset])
    skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    jac_point = jac[:3] - skew @ jac[3:]
    return jac_point.T @ np.array([0.0, 0.0, mass * GRAVITY])


@pytest.mark.parametrize("mass", [0.5, 2.0, 5.0])
def test_payload_changes_gravity_torque_as_pinocchio_predicts(mass: float, rng: np.random.Generator) -> None:
    """A payload of m kg at the tool changes the plant's gravity torque by J_p^T m g, in PyBullet and in the mirror."""
    env = _env(_scenario(mismatch=(Payload(mass=mass),)))
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, N_JOINTS)
        expected = _payload_gravity_change(q, mass, PAYLOAD_OFFSET)
        zero = np.zeros(N_JOINTS)
        simulated = env.plant.rigid_inverse_dynamics(q, zero, zero) - RigidBodyModel().gravity_torque(q)
        mirrored = env.plant.model.gravity_torque(q) - env.nominal_model.gravity_torque(q)
        np.testing.assert_allclose(simulated, expected, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(mirrored, expected, rtol=1e-9, atol=1e-9)
    assert env.nominal_model.arm == PAPER_ARM


@pytest.mark.parametrize("mass", [2.0, 1.37])
def test_payload_pickup_changes_the_plant_at_its_time_only(mass: float) -> None:
    """A payload picked up at 0.2 s leaves the plant unchanged before and adds J_p^T m g after (any mass)."""
    env = _env(_scenario(disturbances=(PayloadPickup(mass=mass, start=0.2),)))
    q_probe, zero = np.array([0.3, -0.5, 0.8, 0.2, 0.6, -0.1]), np.zeros(N_JOINTS)
    before = env.plant.rigid_inverse_dynamics(q_probe, zero, zero)
    hold = env.nominal_model.gravity_torque(env.plant.joint_state()[0])
    for _ in range(200):  # control intervals k = 0..199 end at 0.2 s
        env.step(hold)
    np.testing.assert_array_equal(env.plant.rigid_inverse_dynamics(q_probe, zero, zero), before)
    env.step(hold)  # interval k = 200 starts at 0.2 s: the first with the payload
    after = env.plant.rigid_inverse_dynamics(q_probe, zero, zero)
    np.testing.assert_allclose(after - before, _payload_gravity_change(q_probe, mass, PAYLOAD_OFFSET), atol=1e-9)
    assert env.nominal_model.arm == PAPER_ARM


def test_scaled_inertias_change_the_plant_but_not_the_nominal_model(rng: np.random.Generator) -> None:
    """Links x1.3 scale the plant's rigid M(q) and base parameters by 1.3; the nominal model keeps Table 3."""
    env = _env(_scenario(mismatch=(ScaleInertia(factor=(1.3,) * N_JOINTS),)))
    rotor = np.diag(PAPER_ARM.rotor_inertia)
    q = rng.uniform(-np.pi, np.pi, N_JOINTS)
    np.testing.assert_allclose(
        env.plant.rigid_mass_matrix(q), 1.3 * (env.nominal_model.mass_matrix(q) - rotor), rtol=1e-9, atol=1e-12
    )
    assert env.nominal_model.arm == PAPER_ARM
    identified, residual = identify_base_parameters(env.plant.model.pinocchio_model, PAPER_ARM.rotor_inertia, rng)
    nominal, _ = identify_base_parameters(RigidBodyModel().pinocchio_model, PAPER_ARM.rotor_inertia, rng)
    assert residual < 1e-12
    # Rotor inertia is not a link property: IA3..6 stay, and the Ia1, Ia2 inside ZZG1, ZZG2 stay too.
    rotor_in = {"ZZG1": PAPER_ARM.rotor_inertia[0], "ZZG2": PAPER_ARM.rotor_inertia[1]}
    for name, value in nominal.items():
        rotor = value if name.startswith("IA") else rotor_in.get(name, 0.0)
        expected = 1.3 * (value - rotor) + rotor
        assert identified[name] == pytest.approx(expected, abs=1e-9), name


def test_rotor_inertia_off_in_the_plant_only(rng: np.random.Generator) -> None:
    """With the rotor-inertia factor 0 the plant accelerates like the bare links; the model keeps Ia."""
    env = _env(_scenario(mismatch=(RotorInertia(factor=(0.0,) * N_JOINTS),)))
    q0, qd0 = env.plant.joint_state()[0].copy(), env.plant.joint_state()[1].copy()
    tau = env.nominal_model.gravity_torque(q0) + np.array([1.0, 1.0, 0.5, 1e-3, 1e-3, 1e-4])
    env.step(tau)
    measured = (env.plant.joint_state()[1] - qd0) / DT
    bare = RigidBodyModel(ArmParameters(rotor_inertia=(0.0,) * N_JOINTS))
    np.testing.assert_allclose(measured, bare.forward_dynamics(q0, qd0, tau), rtol=1e-8, atol=1e-8)
    np.testing.assert_array_equal(env.nominal_model.rotor_inertia, PAPER_ARM.rotor_inertia)


def _energy(model: RigidBodyModel, q: np.ndarray, qd: np.ndarray) -> float:
    data = model.pinocchio_model.createData()
    return float(0.5 * qd @ model.mass_matrix(q) @ qd + pin.computePotentialEnergy(model.pinocchio_model, data, q))


def test_friction_dissipates_energy_as_specified() -> None:
    """In a free swing the energy lost equals the work of B qd + Tc tanh(qd / v0) (within integrator drift)."""
    # The wrist terms exercise the stiff implicit case (tiny inertia, Coulomb slope Tc / v0).
    viscous = np.array([0.5, 0.8, 0.3, 2e-3, 2e-3, 1e-3])
    coulomb = np.array([0.4, 0.6, 0.2, 3e-3, 3e-3, 1e-3])
    lossy = ArmParameters(viscous_friction=tuple(viscous), coulomb_friction=tuple(coulomb))
    results = {}
    for label, arm in (("lossless", PAPER_ARM), ("lossy", lossy)):
        dt = 1e-4
        plant = BulletPlant(arm, control_dt=dt)
        plant.reset(np.array([0.3, 0.9, -0.4, 0.5, 0.6, 0.1]), np.zeros(N_JOINTS))
        model = plant.model
        e0, work = _energy(model, *plant.joint_state()), 0.0
        for _ in range(5000):
            plant.step(np.zeros(N_JOINTS))
            qd = plant.joint_state()[1]
            work += dt * float(qd @ model.friction_torque(qd))
        results[label] = (_energy(model, *plant.joint_state()) - e0, work)
        plant.close()
    drift, _ = results["lossless"]
    lost, work = results["lossy"]
    assert work > 1.0  # joules: friction really acted
    assert abs(lost + work) < 0.005 * work + 2 * abs(drift)
    assert abs(drift) < 0.005 * work


def test_friction_exists_in_the_plant_only() -> None:
    """A friction mismatch gives the plant friction torque and leaves the nominal model frictionless."""
    env = _env(_scenario(mismatch=(Friction(viscous=(0.5,) * N_JOINTS, coulomb=(0.2,) * N_JOINTS),)))
    qd = np.array([1.0, -1.0, 0.5, -0.5, 2.0, -2.0])
    expected = 0.5 * qd + 0.2 * np.tanh(qd / 0.01)
    np.testing.assert_allclose(env.plant.model.friction_torque(qd), expected)
    assert not env.nominal_model.has_friction


def test_realistic_arm_has_gear_reflected_rotor_inertia_and_friction(rng: np.random.Generator) -> None:
    """The realistic arm reflects Jm G^2 ~ [0.78, 2.32, 0.58, 0.19, 0.17, 0.19] and B G^2; it steps as modelled."""
    env = _env(_scenario(mismatch=(RealisticArm(),)))
    arm = env.plant.arm
    np.testing.assert_allclose(arm.rotor_inertia, [0.784, 2.325, 0.577, 0.1908, 0.1707, 0.1941], rtol=1e-3)
    gear = np.abs(REALISTIC_GEAR_RATIO)
    np.testing.assert_allclose(arm.viscous_friction, np.asarray(REALISTIC_VISCOUS_FRICTION) * gear**2)
    # Stepped accelerations equal the semi-implicit model at a moving state.
    q0, qd0 = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS)
    env.plant.reset(q0, qd0)
    tau = rng.uniform(-1, 1, N_JOINTS) * 20.0
    expected, _ = env.plant.model.step_acceleration(q0, qd0, tau, DT)
    env.plant.step(tau)
    np.testing.assert_allclose((env.plant.joint_state()[1] - qd0) / DT, expected, rtol=1e-8, atol=1e-8)
    assert env.nominal_model.arm == PAPER_ARM


def test_reset_after_a_payload_pickup_starts_unloaded_and_picks_it_up_again() -> None:
    """After an episode with a pickup, reset restores the unloaded plant, and the pickup repeats at its time."""
    env = _env(_scenario(disturbances=(PayloadPickup(mass=2.0, start=0.1),)))
    q_probe, zero = np.array([0.3, -0.5, 0.8, 0.2, 0.6, -0.1]), np.zeros(N_JOINTS)
    unloaded_arm = env.plant.arm
    unloaded = env.plant.rigid_inverse_dynamics(q_probe, zero, zero)
    hold = env.nominal_model.gravity_torque(np.zeros(N_JOINTS))
    for _ in range(150):
        env.step(hold)
    loaded_arm = env.plant.arm
    loaded = env.plant.rigid_inverse_dynamics(q_probe, zero, zero)
    assert loaded_arm == unloaded_arm.with_payload(2.0, PAYLOAD_OFFSET)
    assert not np.allclose(loaded, unloaded)
    env.reset(seed=0)
    assert env.plant.arm == unloaded_arm
    np.testing.assert_array_equal(env.plant.rigid_inverse_dynamics(q_probe, zero, zero), unloaded)
    for _ in range(100):  # intervals 0..99: before the pickup
        env.step(hold)
    assert env.plant.arm == unloaded_arm
    env.step(hold)  # interval 100 starts at 0.1 s
    assert env.plant.arm == loaded_arm
    np.testing.assert_allclose(env.plant.rigid_inverse_dynamics(q_probe, zero, zero), loaded, atol=1e-12)


def test_band_limited_noise_recursion_matches_the_array_recursion_bit_for_bit(rng: np.random.Generator) -> None:
    """The per-joint float recursion of the torque noise gives exactly the (6,)-array AR(1) recursion."""
    from puma_envs.disturbance import _unit_ar1

    white = rng.standard_normal((500, 6))
    a = 0.88
    gain = np.sqrt(1.0 - a * a)
    expected = np.empty_like(white)
    x = white[0]
    for k in range(len(white)):
        x = x if k == 0 else a * x + gain * white[k]
        expected[k] = x
    assert np.array_equal(_unit_ar1(white, a), expected)
    assert _unit_ar1(white[:0], a).shape == (0, 6)


# -- the JSON form of every disturbance (found by mutation testing: parsing was barely checked) ---------
_U = Uniform


def _every_kind() -> list:
    """One of each disturbance with every optional field set away from its default."""
    return [
        OutputStep(amplitude=(0.1,) * N_JOINTS, start=0.2, duration=0.3),
        TorqueStep(amplitude=tuple(_U(-1.0, 1.0) for _ in range(N_JOINTS)), start=_U(0.1, 0.2), duration=_U(0.05, 0.1)),
        TorqueImpulse(amplitude=(0.01,) * N_JOINTS, start=0.15),
        TorqueSine(amplitude=(1.0,) * N_JOINTS, frequency=_U(1.0, 3.0), phase=0.7, start=0.1, duration=0.2),
        TorqueNoise(amplitude=(0.5,) * N_JOINTS, bandwidth=30.0, start=0.05, duration=0.1),
        SensorNoise(
            position_std=(_U(0.0, 1e-4),) * N_JOINTS, velocity_std=(_U(0.0, 1e-3),) * N_JOINTS, start=_U(0.0, 0.1)
        ),
        PayloadPickup(mass=_U(0.5, 2.0), offset=_U(0.05, 0.1), start=_U(0.1, 0.3)),
    ]


def _every_kind_drawn() -> list:
    """One of each disturbance with every field a range: each must be drawn from the episode's generator."""
    six = (_U(0.1, 0.2),) * N_JOINTS
    return [
        OutputStep(amplitude=six, start=_U(0.1, 0.2), duration=_U(0.05, 0.1)),
        TorqueStep(amplitude=six, start=_U(0.1, 0.2), duration=_U(0.05, 0.1)),
        TorqueImpulse(amplitude=(_U(0.01, 0.02),) * N_JOINTS, start=_U(0.1, 0.2)),
        TorqueSine(
            amplitude=six, frequency=_U(1.0, 3.0), phase=_U(0.0, 1.0), start=_U(0.0, 0.1), duration=_U(0.1, 0.2)
        ),
        TorqueNoise(amplitude=six, bandwidth=_U(20.0, 40.0), start=_U(0.0, 0.1), duration=_U(0.1, 0.2)),
        SensorNoise(
            position_std=(_U(0.0, 1e-4),) * N_JOINTS,
            velocity_std=(_U(0.0, 1e-3),) * N_JOINTS,
            start=_U(0.0, 0.1),
            duration=_U(0.1, 0.2),
        ),
        PayloadPickup(mass=_U(0.5, 2.0), offset=_U(0.05, 0.1), start=_U(0.1, 0.3)),
    ]


_BOTH = [*_every_kind(), *_every_kind_drawn()]
_BOTH_IDS = [f"{d.kind}-fixed" for d in _every_kind()] + [f"{d.kind}-drawn" for d in _every_kind_drawn()]


@pytest.mark.parametrize("disturbance", _BOTH, ids=_BOTH_IDS)
def test_every_disturbance_round_trips_through_json(disturbance: object) -> None:
    """from_json(to_json(d)) == d for every kind, timing and optional fields included."""
    assert disturbance_from_json(disturbance.to_json(), "d") == disturbance


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        ({"kind": "output_step", "amplitude": 0.1}, OutputStep(amplitude=(0.1,) * N_JOINTS, start=0.0, duration=None)),
        ({"kind": "torque_impulse", "amplitude": 0.1}, TorqueImpulse(amplitude=(0.1,) * N_JOINTS, start=0.0)),
        (
            {"kind": "torque_sine", "amplitude": 1.0, "frequency": 2.0},
            TorqueSine((1.0,) * N_JOINTS, 2.0, 0.0, 0.0, None),
        ),
        ({"kind": "sensor_noise"}, SensorNoise((0.0,) * N_JOINTS, (0.0,) * N_JOINTS, 0.0, None)),
        ({"kind": "payload_pickup", "mass": 1.0}, PayloadPickup(mass=1.0, offset=PAYLOAD_OFFSET, start=0.0)),
    ],
    ids=lambda x: x["kind"] if isinstance(x, dict) else "",
)
def test_omitted_fields_take_their_documented_defaults(raw: dict, expected: object) -> None:
    """Missing optional fields: start 0, no end, phase 0, no sensor noise, the payload at PAYLOAD_OFFSET."""
    assert disturbance_from_json(raw, "d") == expected


@pytest.mark.parametrize("disturbance", _every_kind(), ids=lambda d: d.kind)
def test_a_bad_field_is_named_in_the_error(disturbance: object) -> None:
    """Each field of each kind, set to a string, is refused with a ScenarioError naming d.<field>; so is a stray key."""
    good = disturbance.to_json()
    for field in (k for k in good if k != "kind"):
        with pytest.raises(ScenarioError, match=rf"d\.{field}"):
            disturbance_from_json({**good, field: "abc"}, "d")
    with pytest.raises(ScenarioError, match=r"^d: .*stray"):
        disturbance_from_json({**good, "stray": 1}, "d")


def test_a_disturbance_must_be_an_object_with_a_known_kind() -> None:
    """A list, or an unknown kind, raises ScenarioError listing the kinds."""
    for raw in ([1, 2], {"kind": "earthquake"}):
        with pytest.raises(ScenarioError, match="must be one of"):
            disturbance_from_json(raw, "d")


@pytest.mark.parametrize("disturbance", _BOTH, ids=_BOTH_IDS)
def test_a_realized_summary_names_every_drawn_value(disturbance: object, rng: np.random.Generator) -> None:
    """realize() reports kind, timing and every drawn value under its field's name, ranges inside their bounds."""
    schedule = Schedule(control_dt=DT, n_steps=500)
    summary = disturbance.realize(schedule, rng)
    # Drawn from the generator it is given: the same seed draws the same values.
    same = [d.realize(Schedule(control_dt=DT, n_steps=500), np.random.default_rng(7)) for d in (disturbance,) * 2]
    assert same[0] == same[1]
    spec = disturbance.to_json()
    assert set(summary) == set(spec)
    assert summary["kind"] == disturbance.kind
    for key, value in spec.items():
        if isinstance(value, dict):  # {"uniform": [low, high]}
            low, high = value["uniform"]
            drawn = np.asarray(summary[key])  # a per-joint range written once: six draws
            assert np.all((low <= drawn) & (drawn <= high))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            assert all(v["uniform"][0] <= s <= v["uniform"][1] for v, s in zip(value, summary[key], strict=True))
        elif value is None:
            assert summary[key] is None
        elif key != "kind":
            # A per-joint value written once in JSON is six equal values in the summary.
            assert np.allclose(summary[key], value, rtol=1e-12, atol=0.0)


def test_an_impulse_adds_to_the_other_input_torques() -> None:
    """An impulse inside a torque step: that interval carries step + impulse / dt, the others the step alone."""
    schedule = Schedule(control_dt=DT, n_steps=500)
    rng = np.random.default_rng(0)
    TorqueStep(amplitude=(2.0,) * N_JOINTS, start=0.1, duration=0.1).realize(schedule, rng)
    TorqueImpulse(amplitude=(0.01,) * N_JOINTS, start=0.15).realize(schedule, rng)
    np.testing.assert_allclose(schedule.input_torque[150], 2.0 + 0.01 / DT)
    np.testing.assert_allclose(schedule.input_torque[149], 2.0)
    np.testing.assert_allclose(schedule.input_torque[151], 2.0)


def test_two_pickups_load_their_payloads_at_their_offsets_and_times() -> None:
    """Pickups at 0.1 s and 0.3 s, at a non-default offset: the plant's arm changes at exactly those intervals."""
    pickups = (PayloadPickup(mass=1.0, offset=0.12, start=0.1), PayloadPickup(mass=0.5, offset=0.05, start=0.3))
    env = _env(_scenario(disturbances=pickups))
    hold = env.nominal_model.gravity_torque(env.plant.joint_state()[0])
    one = PAPER_ARM.with_payload(1.0, 0.12)
    arms = []
    for _ in range(301):
        env.step(hold)
        arms.append(env.plant.arm)
    assert arms[99] == PAPER_ARM and arms[100] == one and arms[299] == one
    assert arms[300] == one.with_payload(0.5, 0.05)
    env.close()


def test_the_trace_reports_each_periods_disturbance_torque() -> None:
    """With action_repeat = 10, info["trace"]["disturbance_torque"] holds the schedule's input torque of each period."""
    env = _env(_scenario(disturbances=(TorqueSine(amplitude=(1.0,) * N_JOINTS, frequency=5.0),)), action_repeat=10)
    hold = env.nominal_model.gravity_torque(env.plant.joint_state()[0])
    schedule = env.episode.schedule
    for step in range(3):
        _, _, _, _, info = env.step(hold)
        np.testing.assert_array_equal(
            info["trace"]["disturbance_torque"], schedule.input_torque[10 * step : 10 * step + 10]
        )
    env.close()


def test_attaching_an_inner_loop_needs_a_reset_before_the_next_step() -> None:
    """set_inner_loop takes effect from the next reset: stepping before it raises instead of mixing two laws."""
    env = _env(_scenario())
    env.set_inner_loop(None)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_JOINTS))
    env.close()


@pytest.mark.parametrize(
    "disturbance",
    [
        OutputStep(amplitude=(0.1,) * N_JOINTS, start=0.1, duration=0.1),
        TorqueStep(amplitude=(1.0,) * N_JOINTS, start=0.1, duration=0.1),
        TorqueSine(amplitude=(1.0,) * N_JOINTS, frequency=7.0, phase=0.3, start=0.1, duration=0.1),
        TorqueNoise(amplitude=(1.0,) * N_JOINTS, bandwidth=20.0, start=0.1, duration=0.1),
        SensorNoise(position_std=(1e-3,) * N_JOINTS, velocity_std=(1e-2,) * N_JOINTS, start=0.1, duration=0.1),
    ],
    ids=lambda d: d.kind,
)
def test_a_disturbance_acts_only_in_its_window_and_adds_to_what_is_there(disturbance: object) -> None:
    """Realized twice into one schedule it gives the sum of two separate realizations, zero outside [0.1, 0.2) s."""
    fields = ("input_torque", "output_offset", "position_noise", "velocity_noise")
    both, first, second = (Schedule(control_dt=DT, n_steps=400) for _ in range(3))
    rng = np.random.default_rng(3)
    disturbance.realize(both, rng)
    disturbance.realize(both, rng)
    rng = np.random.default_rng(3)
    disturbance.realize(first, rng)
    disturbance.realize(second, rng)
    touched = False
    for name in fields:
        total = getattr(both, name)
        np.testing.assert_allclose(total, getattr(first, name) + getattr(second, name), rtol=1e-12, atol=1e-15)
        inside = np.zeros(len(total), dtype=bool)
        inside[100:200] = True
        assert not total[~inside].any(), name
        touched |= bool(total[inside].any())
    assert touched


def test_a_torque_sine_starts_at_its_phase_at_its_start_time() -> None:
    """A sine from 0.1 s: tau(t) = A sin(2 pi f (t - 0.1) + phase) on its window."""
    schedule = Schedule(control_dt=DT, n_steps=400)
    # 3.7 Hz: no whole number of periods in 2 x 0.1 s, so t + 0.1 would not pass for t - 0.1.
    TorqueSine(amplitude=(2.0,) * N_JOINTS, frequency=3.7, phase=0.4, start=0.1, duration=0.2).realize(
        schedule, np.random.default_rng(0)
    )
    t = np.arange(100, 300) * DT
    np.testing.assert_allclose(schedule.input_torque[100:300, 0], 2.0 * np.sin(2 * np.pi * 3.7 * (t - 0.1) + 0.4))
