"""The PUMA 560 model: URDF, Table 3 dynamics, rotor inertia, PyBullet agreement."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet
import pytest
from pybullet_utils import bullet_client

import puma_envs
from puma_envs.constants import (
    GRAVITY,
    LINK_INERTIALS,
    N_JOINTS,
    ROTOR_INERTIA,
    TABLE3_BASE_PARAMETERS,
    TABLE3_ZZG5_PRINTED,
)
from puma_envs.identification import (
    identify_base_parameters,
    is_physically_consistent,
    table3_standard_parameters,
)
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.urdf import build_urdf


def _random_states(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    return [
        (rng.uniform(-np.pi, np.pi, N_JOINTS), rng.uniform(-3, 3, N_JOINTS), rng.uniform(-20, 20, N_JOINTS))
        for _ in range(n)
    ]


def test_shipped_urdf_is_generated_from_constants() -> None:
    """The packaged URDF is exactly what the constants module generates (one source of numbers)."""
    with open(puma_envs.PUMA560_URDF) as f:
        assert f.read() == build_urdf()


def test_urdf_and_rotor_inertia_give_table3_torques(rng: np.random.Generator) -> None:
    """Regressor torques of the URDF + rotor inertia equal the Table 3 base model's to 1e-9 relative."""
    model = pin.buildModelFromXML(build_urdf())
    data = model.createData()
    pi_urdf = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, N_JOINTS + 1)])
    pi_table, rotor_table = table3_standard_parameters()
    rotor = np.asarray(ROTOR_INERTIA)
    for q, qd, qdd in _random_states(rng, 200):
        regressor = pin.computeJointTorqueRegressor(model, data, q, qd, qdd)
        tau_urdf = regressor @ pi_urdf + rotor * qdd
        tau_table = regressor @ pi_table + rotor_table * qdd
        assert np.max(np.abs(tau_urdf - tau_table)) <= 1e-9 * np.max(np.abs(tau_table))


def test_identified_base_parameters_are_table3_with_only_zzg5_corrected(rng: np.random.Generator) -> None:
    """Identifying the URDF's base parameters returns every Table 3 entry; only ZZG5 differs from print."""
    model = pin.buildModelFromXML(build_urdf())
    identified, residual = identify_base_parameters(model, ROTOR_INERTIA, rng)
    # Zero residual: every base parameter Table 3 leaves out is zero in the URDF.
    assert residual < 1e-12
    scale = max(abs(v) for v in TABLE3_BASE_PARAMETERS.values())
    for name, value in TABLE3_BASE_PARAMETERS.items():
        assert identified[name] == pytest.approx(value, abs=1e-9 * scale), name
    printed = dict(TABLE3_BASE_PARAMETERS, ZZG5=TABLE3_ZZG5_PRINTED)
    deviating = [n for n in printed if abs(identified[n] - printed[n]) > 1e-9 * scale]
    assert deviating == ["ZZG5"]


def test_printed_zzg5_is_unphysical_and_the_correction_is_not() -> None:
    """Link 5's triangle inequality forces XXR5 <= ZZR5: the printed ZZG5 breaks it, 6.9e-4 does not."""
    assert TABLE3_BASE_PARAMETERS["XXG5"] > TABLE3_ZZG5_PRINTED
    assert TABLE3_BASE_PARAMETERS["XXG5"] <= TABLE3_BASE_PARAMETERS["ZZG5"]
    # The inequality itself: XXR5 - ZZR5 = XX5 - YY5 - ZZ5 (about the origin) <= 0 for any real body.
    link5 = LINK_INERTIALS[4]
    ixx, iyy, izz = link5.inertia[:3]
    assert ixx - iyy - izz <= 0.0


@pytest.mark.parametrize("j", range(N_JOINTS))
def test_every_link_inertia_is_physically_consistent(j: int) -> None:
    """Each link has positive mass and principal moments satisfying the triangle inequality."""
    assert is_physically_consistent(LINK_INERTIALS[j])


def test_consistency_check_rejects_a_broken_inertia() -> None:
    """The physical-consistency check can fail: a moment larger than the sum of the others is rejected."""
    link = LINK_INERTIALS[4]
    broken = type(link)(mass=link.mass, com=link.com, inertia=(1.0, 0.1, 0.1, 0.0, 0.0, 0.0))
    assert not is_physically_consistent(broken)


def test_mass_matrix_includes_rotor_inertia(rng: np.random.Generator) -> None:
    """A(q) of the model equals the rigid-body inertia plus diag(Ia)."""
    with_rotor = RigidBodyModel(PAPER_ARM)
    without = RigidBodyModel(type(PAPER_ARM)(rotor_inertia=(0.0,) * N_JOINTS))
    q = rng.uniform(-np.pi, np.pi, N_JOINTS)
    np.testing.assert_allclose(
        with_rotor.mass_matrix(q) - without.mass_matrix(q), np.diag(ROTOR_INERTIA), rtol=0, atol=1e-14
    )


def test_mass_matrix_at_zero_matches_the_documented_light_wrist() -> None:
    """M(0)'s diagonal is ~[2.45, 2.57, 0.317, 3.9e-3, 7.2e-4, 3.9e-5] kg m^2, as the README states."""
    diag = np.diag(RigidBodyModel().mass_matrix(np.zeros(N_JOINTS)))
    np.testing.assert_allclose(diag, [2.45, 2.57, 0.317, 3.9e-3, 7.2e-4, 3.9e-5], rtol=0.02)


def test_model_dynamics_are_mutually_consistent(rng: np.random.Generator) -> None:
    """inverse_dynamics = A qdd + H and forward_dynamics inverts it."""
    model = RigidBodyModel()
    for q, qd, qdd in _random_states(rng, 20):
        tau = model.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(tau, model.mass_matrix(q) @ qdd + model.bias_torque(q, qd), rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(model.bias_torque(q, np.zeros(N_JOINTS)), model.gravity_torque(q), atol=1e-12)


def test_pybullet_and_pinocchio_agree_on_the_shipped_urdf(rng: np.random.Generator) -> None:
    """PyBullet (inertia from file) and pinocchio agree on M(q), g(q) and inverse dynamics to 1e-9."""
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        client.setGravity(0.0, 0.0, -GRAVITY)
        body = client.loadURDF(puma_envs.PUMA560_URDF, useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        model = pin.buildModelFromXML(build_urdf())
        data = model.createData()
        zero = [0.0] * N_JOINTS
        for q, qd, qdd in _random_states(rng, 50):
            mass_b = np.array(client.calculateMassMatrix(body, q.tolist()))
            mass_p = pin.crba(model, data, q)
            mass_p = np.triu(mass_p) + np.triu(mass_p, 1).T
            np.testing.assert_allclose(mass_b, mass_p, rtol=0, atol=1e-9 * np.max(np.abs(mass_p)))
            grav_b = np.array(client.calculateInverseDynamics(body, q.tolist(), zero, zero))
            grav_p = pin.computeGeneralizedGravity(model, data, q)
            np.testing.assert_allclose(grav_b, grav_p, rtol=0, atol=1e-9 * np.max(np.abs(grav_p)))
            tau_b = np.array(client.calculateInverseDynamics(body, q.tolist(), qd.tolist(), qdd.tolist()))
            tau_p = pin.rnea(model, data, q, qd, qdd)
            np.testing.assert_allclose(tau_b, tau_p, rtol=0, atol=1e-9 * np.max(np.abs(tau_p)))
    finally:
        client.disconnect()


def test_gravity_on_joint_2_is_about_mxg2_g() -> None:
    """With the arm stretched horizontally, joint 2 holds ~ MXG2 g (the ~52 N m the README quotes)."""
    tau = RigidBodyModel().gravity_torque(np.zeros(N_JOINTS))
    assert abs(tau[1]) == pytest.approx(TABLE3_BASE_PARAMETERS["MXG2"] * GRAVITY, rel=0.01)


# Corke's standard-DH PUMA 560 (Robotics Toolbox for Python 1.5.0, models.DH.Puma560):
# (a, d, alpha) per joint, m and rad, and its qlim in degrees. Facts of that model,
# restated here so the test can compare our arm with it.
_RTB_DH = ((0.0, 0.0, np.pi / 2), (0.4318, 0.0, 0.0), (0.0203, 0.15005, -np.pi / 2), (0.0, 0.4318, np.pi / 2))
_RTB_DH += ((0.0, 0.0, -np.pi / 2), (0.0, 0.0, 0.0))
_RTB_QLIM_DEG = ((-160, 160), (-45, 225), (-225, 45), (-110, 170), (-100, 100), (-266, 266))


def _rtb_pose(q: np.ndarray) -> np.ndarray:
    """Tool pose (4x4) of Corke's standard-DH model: prod Rz(q) Tz(d) Tx(a) Rx(alpha)."""
    pose = np.eye(4)
    for (a, d, alpha), theta in zip(_RTB_DH, q, strict=True):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        pose = pose @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return pose


def test_our_arm_is_corkes_puma_upside_down_with_joint_one_reversed(rng: np.random.Generator) -> None:
    """Our tool pose equals Rx(pi) times Corke's at (-q1, q2..q6): the same arm hung from the ceiling."""
    model = RigidBodyModel().pinocchio_model
    data = model.createData()
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # Rx(pi): the base turned upside down
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, N_JOINTS)
        pin.forwardKinematics(model, data, q)
        ours = data.oMi[N_JOINTS].homogeneous
        theirs = flip @ _rtb_pose(q * np.array([-1.0, 1, 1, 1, 1, 1]))
        np.testing.assert_allclose(ours, theirs, atol=1e-12)
    # Gravity (-z in our base) points up in Corke's base: at q = 0 our forearm hangs below the elbow.
    pin.forwardKinematics(model, data, np.zeros(N_JOINTS))
    elbow, wrist = data.oMi[3].translation, data.oMi[4].translation
    assert wrist[2] < elbow[2] - 0.4


def test_joint_limits_are_corkes_in_our_convention() -> None:
    """JOINT_LIMITS are Corke's qlim: joints 2-6 share his angles and joint 1's reversed range is symmetric."""
    from puma_envs.constants import JOINT_LIMITS, JOINT_LIMITS_DEG

    for j, ((low, high), (rtb_low, rtb_high)) in enumerate(zip(JOINT_LIMITS_DEG, _RTB_QLIM_DEG, strict=True)):
        if j == 0:  # q1 = -q1_rtb: the range maps to [-high, -low]
            rtb_low, rtb_high = -rtb_high, -rtb_low
        assert (low, high) == (rtb_low, rtb_high)
    np.testing.assert_allclose(np.degrees(np.asarray(JOINT_LIMITS)), np.asarray(JOINT_LIMITS_DEG), rtol=1e-15)
    # The paper's motion lies inside the limits (joint 3 with 0.29 rad to spare).
    target = np.asarray(puma_envs.constants.PAPER_TARGET)
    assert np.all(target > np.asarray(JOINT_LIMITS)[:, 0]) and np.all(target < np.asarray(JOINT_LIMITS)[:, 1])


@pytest.mark.parametrize("mass", [0.5, 1.0, 3.0])
def test_a_point_mass_adds_by_the_parallel_axis_theorem(mass: float, rng: np.random.Generator) -> None:
    """add_point_mass gives the combined mass, centre of mass and inertia about it (Steiner), for any position."""
    from puma_envs.model import add_point_mass, inertia_matrix

    link = LINK_INERTIALS[2]
    p = rng.uniform(-0.3, 0.3, 3)
    out = add_point_mass(link, mass, tuple(p))
    m0, c0 = link.mass, np.array(link.com)
    total = m0 + mass
    com = (m0 * c0 + mass * p) / total
    assert out.mass == pytest.approx(total, rel=1e-14)
    assert np.allclose(out.com, com, rtol=0, atol=1e-15)

    def steiner(m: float, d: np.ndarray) -> np.ndarray:
        return m * (d @ d * np.eye(3) - np.outer(d, d))

    expected = inertia_matrix(link) + steiner(m0, c0 - com) + steiner(mass, p - com)
    assert np.allclose(inertia_matrix(out), expected, rtol=0, atol=1e-14)
    # Integer positions are positions too.
    assert add_point_mass(link, mass, (0, 0, 1)).com == add_point_mass(link, mass, (0.0, 0.0, 1.0)).com
    assert add_point_mass(link, 0.0, tuple(p)) == link


@pytest.mark.parametrize(
    "field", ["rotor_inertia", "viscous_friction", "coulomb_friction", "coulomb_friction_negative"]
)
@pytest.mark.parametrize("bad", [(1.0,) * 5, (1.0, 1.0, 1.0, 1.0, 1.0, -1.0), (1.0, 1.0, 1.0, 1.0, 1.0, float("nan"))])
def test_arm_parameters_refuse_bad_per_joint_values_naming_the_field(field: str, bad: tuple[float, ...]) -> None:
    """Six finite values >= 0 per drive-train field, or a ValueError naming the field."""
    import dataclasses

    with pytest.raises(ValueError, match=f"^{field} needs 6 finite values >= 0"):
        dataclasses.replace(PAPER_ARM, **{field: bad})


def test_scaling_links_needs_one_factor_per_link_and_scales_mass_and_inertia_only() -> None:
    """with_scaled_links scales each mass and inertia by its factor, keeps the centres of mass, needs 6 factors."""
    factors = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
    scaled = PAPER_ARM.with_scaled_links(factors)
    for link, new, f in zip(PAPER_ARM.links, scaled.links, factors, strict=True):
        assert new.mass == link.mass * f and new.com == link.com
        assert new.inertia == tuple(i * f for i in link.inertia)
    for wrong in (factors[:5], (*factors, 1.0)):
        with pytest.raises(ValueError):
            PAPER_ARM.with_scaled_links(wrong)


def test_a_payload_adds_the_gravity_torque_of_a_point_mass_along_z6(rng: np.random.Generator) -> None:
    """with_payload(m, d) adds g(q) = d/dq (m g z(q)), z the height of the point d along z6 from the wrist centre."""
    mass, offset = 2.5, 0.1
    bare, loaded = RigidBodyModel(PAPER_ARM), RigidBodyModel(PAPER_ARM.with_payload(mass, offset))
    model = bare.pinocchio_model
    data = model.createData()

    def height(q: np.ndarray) -> float:
        pin.forwardKinematics(model, data, q)
        return float(data.oMi[N_JOINTS].act(np.array([0.0, 0.0, offset]))[2])

    h = 1e-6
    for q, _, _ in _random_states(rng, 4):
        grad = np.array([(height(q + h * e) - height(q - h * e)) / (2 * h) for e in np.eye(N_JOINTS)])
        added = loaded.gravity_torque(q) - bare.gravity_torque(q)
        np.testing.assert_allclose(added, mass * GRAVITY * grad, atol=1e-6)


def test_arm_description_lists_every_parameter() -> None:
    """to_dict (episode summaries, hashes) holds every link's mass, com and inertia and the drive train, by name."""
    arm = PAPER_ARM.with_payload(1.5)
    d = arm.to_dict()
    assert d["links"] == [{"mass": k.mass, "com": list(k.com), "inertia": list(k.inertia)} for k in arm.links]
    assert d["rotor_inertia"] == list(arm.rotor_inertia)
    assert d["viscous_friction"] == list(arm.viscous_friction)
    assert d["coulomb_friction"] == list(arm.coulomb_friction)
    assert d["coulomb_friction_negative"] is None


def test_realistic_arm_keeps_the_links_it_is_given() -> None:
    """realistic_arm(links) puts Corke's drive train on the given links, not on the paper's."""
    from puma_envs.model import realistic_arm

    links = PAPER_ARM.with_payload(2.0).links
    assert realistic_arm(links).links == links
    assert realistic_arm().links == PAPER_ARM.links


def test_friction_enters_inverse_dynamics_and_bias_as_specified(rng: np.random.Generator) -> None:
    """With friction, tau = A qdd + h + B qd + Tc tanh(qd / v0), in inverse_dynamics and in bias_torque alike."""
    from puma_envs.constants import FRICTION_SMOOTHING_SPEED
    from puma_envs.model import realistic_arm

    arm = realistic_arm()
    model, rigid = RigidBodyModel(arm), RigidBodyModel(_without_friction(arm))
    b = np.asarray(arm.viscous_friction)
    pos, neg = np.asarray(arm.coulomb_friction), np.asarray(arm.coulomb_friction_negative)
    for q, qd, qdd in _random_states(rng, 5):
        coulomb = np.where(qd >= 0.0, pos, neg)
        friction = b * qd + coulomb * np.tanh(qd / FRICTION_SMOOTHING_SPEED)
        assert np.allclose(model.bias_torque(q, qd), rigid.bias_torque(q, qd) + friction, rtol=1e-12, atol=1e-12)
        expected = rigid.inverse_dynamics(q, qd, qdd) + friction
        assert np.allclose(model.inverse_dynamics(q, qd, qdd), expected, rtol=1e-12, atol=1e-12)
        assert np.allclose(model.forward_dynamics(q, qd, expected), qdd, rtol=1e-9, atol=1e-9)


def _without_friction(arm: ArmParameters) -> ArmParameters:
    """The same arm without friction (rotor inertia kept)."""
    import dataclasses

    zero = (0.0,) * N_JOINTS
    return dataclasses.replace(arm, viscous_friction=zero, coulomb_friction=zero, coulomb_friction_negative=None)
