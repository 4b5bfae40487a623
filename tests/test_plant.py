"""The PyBullet plant simulates the Table 3 dynamics, rotor inertia included."""

from __future__ import annotations

import dataclasses
import os
import tempfile

import numpy as np
import pytest

from puma_envs.constants import N_JOINTS, ROTOR_INERTIA
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.plant import BulletPlant

DT = 1e-3
# Semi-implicit Euler makes (qd1 - qd0) / dt exactly the acceleration PyBullet
# solved for at (q0, qd0); what remains is two different O(n) rigid-body
# solvers' rounding (PyBullet's Featherstone vs pinocchio's ABA), measured here
# at ~1e-11 relative. 1e-8 leaves margin and still sees a rotor inertia of 3.3e-5.
ACCEL_RTOL = 1e-8


def _torques(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1, 1, N_JOINTS) * np.array([60.0, 120.0, 50.0, 2.0, 2.0, 1.0])


@pytest.fixture
def plant() -> BulletPlant:
    """A fresh plant of the paper's arm."""
    p = BulletPlant(PAPER_ARM, control_dt=DT)
    yield p
    p.close()


def _measured_acceleration(plant: BulletPlant, q0: np.ndarray, qd0: np.ndarray, tau: np.ndarray) -> np.ndarray:
    plant.reset(q0, qd0)
    qd_before = plant.joint_state()[1].copy()
    plant.step(tau)
    return (plant.joint_state()[1] - qd_before) / DT


def test_stepped_acceleration_equals_table3_forward_dynamics_with_rotor_inertia(
    plant: BulletPlant, rng: np.random.Generator
) -> None:
    """Joint accelerations measured from the stepped simulation equal (A + Ia)^-1 (tau - H)."""
    model = RigidBodyModel(PAPER_ARM)
    for _ in range(50):
        q0, qd0, tau = rng.uniform(-np.pi, np.pi, N_JOINTS), rng.uniform(-3, 3, N_JOINTS), _torques(rng)
        measured = _measured_acceleration(plant, q0, qd0, tau)
        expected = model.forward_dynamics(q0, qd0, tau)
        np.testing.assert_allclose(measured, expected, rtol=ACCEL_RTOL, atol=ACCEL_RTOL * np.max(np.abs(expected)))


def test_acceleration_test_detects_missing_rotor_inertia(plant: BulletPlant, rng: np.random.Generator) -> None:
    """The tolerance above is tight enough to tell the plant from an arm without rotor inertia."""
    no_rotor = RigidBodyModel(ArmParameters(rotor_inertia=(0.0,) * N_JOINTS))
    q0, qd0, tau = rng.uniform(-np.pi, np.pi, N_JOINTS), rng.uniform(-3, 3, N_JOINTS), _torques(rng)
    measured = _measured_acceleration(plant, q0, qd0, tau)
    wrong = no_rotor.forward_dynamics(q0, qd0, tau)
    assert np.max(np.abs(measured - wrong)) > 100 * ACCEL_RTOL * np.max(np.abs(wrong))


def test_integration_is_semi_implicit_euler(plant: BulletPlant, rng: np.random.Generator) -> None:
    """q advances with the *new* speed: q1 = q0 + dt qd1 (what PFC's plant model must assume)."""
    q0, qd0 = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS)
    plant.reset(q0, qd0)
    plant.step(_torques(rng))
    q1, qd1 = plant.joint_state()
    np.testing.assert_allclose(q1, q0 + DT * qd1, rtol=0, atol=1e-15)


def test_free_swing_follows_undamped_semi_implicit_euler(plant: BulletPlant) -> None:
    """A 1 s free swing through the joint limits matches semi-implicit Euler on pinocchio: no damping, motors, stops."""
    model = RigidBodyModel(PAPER_ARM)
    q = np.array([0.3, 1.8, -0.4, 0.5, 1.7, 0.1])  # joints 2 and 5 start near their limits
    qd = np.array([0.0, 2.0, 0.0, 0.0, 3.0, 0.0])
    plant.reset(q, qd)
    zero = np.zeros(N_JOINTS)
    for _ in range(1000):
        qd = qd + DT * model.forward_dynamics(q, qd, zero)
        q = q + DT * qd
        plant.step(zero)
    q_plant, qd_plant = plant.joint_state()
    assert np.max(np.abs(qd)) > 3.0  # the arm really swung
    np.testing.assert_allclose(q_plant, q, rtol=0, atol=1e-6)
    np.testing.assert_allclose(qd_plant, qd, rtol=0, atol=1e-5)


def test_substeps_split_the_control_period(rng: np.random.Generator) -> None:
    """With n substeps the torque is held over n physics steps of dt/n (zero-order hold)."""
    q0, qd0, tau = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS), _torques(rng)
    one = BulletPlant(control_dt=DT, substeps=4)
    fine = BulletPlant(control_dt=DT / 4, substeps=1)
    try:
        one.reset(q0, qd0)
        fine.reset(q0, qd0)
        one.step(tau)
        for _ in range(4):
            fine.step(tau)
        np.testing.assert_array_equal(one.state_vector(), fine.state_vector())
    finally:
        one.close()
        fine.close()


def test_reloading_the_arm_leaves_exactly_one_body_in_the_simulation() -> None:
    """Each load_arm removes the previous body, the first one included: reloads leak no bodies."""
    plant = BulletPlant()
    for mass in (1.0, 2.0, 0.5):
        plant.load_arm(PAPER_ARM.with_payload(mass))
        assert plant._client.getNumBodies() == 1
    plant.close()


def test_reloaded_arm_follows_the_new_parameters(plant: BulletPlant, rng: np.random.Generator) -> None:
    """Loading different parameters changes the simulated dynamics, rotor-inertia correction included."""
    heavier = ArmParameters(
        links=tuple(dataclasses.replace(link, mass=1.3 * link.mass) for link in PAPER_ARM.links),
        rotor_inertia=tuple(2.0 * ia for ia in ROTOR_INERTIA),
    )
    plant.load_arm(heavier)
    q0, qd0, tau = rng.uniform(-np.pi, np.pi, N_JOINTS), rng.uniform(-3, 3, N_JOINTS), _torques(rng)
    measured = _measured_acceleration(plant, q0, qd0, tau)
    expected = RigidBodyModel(heavier).forward_dynamics(q0, qd0, tau)
    nominal = RigidBodyModel(PAPER_ARM).forward_dynamics(q0, qd0, tau)
    np.testing.assert_allclose(measured, expected, rtol=ACCEL_RTOL, atol=ACCEL_RTOL * np.max(np.abs(expected)))
    assert np.max(np.abs(measured - nominal)) > 1e-3 * np.max(np.abs(nominal))


def test_pybullet_diagnostics_follow_every_reload_of_the_arm() -> None:
    """Reloading paper <-> payload arms 20 times: PyBullet's rigid g(q) always matches the arm loaded now.

    PyBullet alone serves a removed body's cached inverse dynamics to a reloaded
    body with the same id about 4 times in 10; the plant's diagnostics must not.
    """
    q, zero = np.array([0.3, -0.5, 0.8, 0.2, 0.6, -0.1]), np.zeros(N_JOINTS)
    arms = (PAPER_ARM, PAPER_ARM.with_payload(2.0))
    expected = [RigidBodyModel(a).gravity_torque(q) for a in arms]
    plant = BulletPlant()
    for i in range(20):
        plant.load_arm(arms[i % 2])
        np.testing.assert_allclose(plant.rigid_inverse_dynamics(q, zero, zero), expected[i % 2], atol=1e-9)
    plant.close()
    plant.close()


def test_each_loaded_arm_is_simulated_with_its_own_links() -> None:
    """Arms loaded one after another (all through the same in-memory file path) each get their own link masses."""
    plant = BulletPlant(PAPER_ARM, control_dt=DT)
    try:
        client = plant._client
        for mass in (0.5, 2.0, 0.0, 3.5):
            arm = PAPER_ARM.with_payload(mass)
            plant.load_arm(arm)
            masses = [client.getDynamicsInfo(plant._body, j)[0] for j in range(N_JOINTS)]
            assert masses == [link.mass for link in arm.links]
    finally:
        plant.close()


def test_the_plant_body_has_no_joint_limits_or_visuals() -> None:
    """PyBullet sees continuous joints (no limit constraint to solve) and no visual shapes (the scene draws)."""
    plant = BulletPlant(PAPER_ARM, control_dt=DT)
    try:
        client = plant._client
        for j in range(N_JOINTS):
            lower, upper = client.getJointInfo(plant._body, j)[8:10]
            assert lower > upper  # PyBullet's mark of a joint without limits
        assert not client.getVisualShapeData(plant._body)
    finally:
        plant.close()


def test_a_randomized_reset_writes_no_file(monkeypatch: pytest.MonkeyPatch) -> None:
    """Loading a new arm goes through an in-memory file: no temporary directory is ever made (Linux)."""
    if not hasattr(os, "memfd_create"):
        pytest.skip("in-memory files need os.memfd_create (Linux)")

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a temporary directory was created")

    monkeypatch.setattr(tempfile, "TemporaryDirectory", refuse)
    monkeypatch.setattr(tempfile, "NamedTemporaryFile", refuse)
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    plant = BulletPlant(PAPER_ARM, control_dt=DT)
    try:
        plant.load_arm(PAPER_ARM.with_payload(1.0))
        assert plant.arm == PAPER_ARM.with_payload(1.0)
    finally:
        plant.close()
