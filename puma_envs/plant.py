"""The simulated arm: a PyBullet multibody with exact rotor inertia.

PyBullet has no rotor inertia (armature) and no joint friction we trust. Each
physics substep we compute the acceleration the full arm would have,
qdd = (A + Ia)^-1 (tau - H - f(qd)), with pinocchio's ABA on a model that mirrors
the plant's parameters (friction f linearly implicit, see
``RigidBodyModel.step_acceleration``), and command tau_bullet = tau - f - Ia qdd.
PyBullet's rigid-body solve then yields exactly that qdd (A qdd = tau_bullet - H),
and it integrates it with semi-implicit Euler. There are no contacts, so nothing
else enters the solve.

This module is the only place that talks to PyBullet's joint API.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio

from puma_envs.bullet import bullet_client, connect, pybullet
from puma_envs.constants import CONTROL_DT, GRAVITY, N_JOINTS
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.urdf import build_urdf

# PyBullet clamps joint speed at 100 rad/s by default; a diverging controller
# must be seen diverging, so the clamp is lifted far above anything physical.
_MAX_JOINT_VELOCITY = 1e6


def load_body(
    client: bullet_client.BulletClient, arm: ArmParameters, visuals: bool = False, pedestal: bool = True
) -> int:
    """Load ``arm``'s rigid links into ``client`` (continuous joints, no hard stops); returns the body id.

    PyBullet's ``loadURDF`` reads files only. On Linux the text goes to an
    anonymous in-memory file (``memfd``), so a reset writes nothing to disk and
    leaves nothing behind; elsewhere it lives in a temporary directory just long
    enough to be read.
    """
    text = build_urdf(arm.links, hard_stops=False, visuals=visuals, pedestal=pedestal)
    flags = pybullet.URDF_USE_INERTIA_FROM_FILE | (0 if visuals else pybullet.URDF_IGNORE_VISUAL_SHAPES)
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("puma560.urdf")
        try:
            os.write(fd, text.encode())
            return int(client.loadURDF(f"/proc/self/fd/{fd}", useFixedBase=True, flags=flags))
        finally:
            os.close(fd)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "arm.urdf"
        path.write_text(text)
        return int(client.loadURDF(str(path), useFixedBase=True, flags=flags))


def joint_state_row(states: Sequence[tuple[Any, ...]]) -> tuple[float, ...]:
    """(q, qd) as 12 floats from ``pybullet.getJointStates`` of the six joints (rad, rad/s).

    Unpacked by position, which is as strict as ``zip(*states, strict=True)`` (six states of four
    fields, or a ValueError) at half its cost: this runs after every physics step.
    """
    (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _), (q3, v3, _, _), (q4, v4, _, _), (q5, v5, _, _) = states
    return (q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5)


class BulletPlant:
    """PyBullet simulation of the arm, stepped one control period at a time.

    Args:
        arm: Parameters of the simulated arm.
        control_dt: Control period (s); torques are held over it (zero-order hold).
        substeps: Physics steps per control period (>= 1).

    The plant never renders (:mod:`puma_envs.render` draws a scene of its own), so
    its body has no visual shapes: they would cost 3 ms per load and nothing else.
    """

    def __init__(
        self,
        arm: ArmParameters = PAPER_ARM,
        control_dt: float = CONTROL_DT,
        substeps: int = 1,
    ) -> None:
        self.control_dt = float(control_dt)
        self.substeps = int(substeps)
        self._physics_dt = self.control_dt / self.substeps
        self._client = connect()
        self._client.setGravity(0.0, 0.0, -GRAVITY)
        # PyBullet caches loaded files by path, and every in-memory URDF has the
        # same kind of path (/proc/self/fd/N): without this a new arm would get
        # an earlier arm's links (measured).
        self._client.setPhysicsEngineParameter(fixedTimeStep=self._physics_dt, numSubSteps=0, enableFileCaching=0)
        self._joints = list(range(N_JOINTS))
        self._body = -1
        self._q = np.zeros(N_JOINTS)
        self._qd = np.zeros(N_JOINTS)
        self._diagnostics: bullet_client.BulletClient | None = None
        self._diagnostic_bodies: dict[ArmParameters, int] = {}
        self.load_arm(arm)

    # -- set-up ------------------------------------------------------------------
    def load_arm(self, arm: ArmParameters) -> None:
        """(Re)load the simulated arm with new parameters; the joint state is kept."""
        client = self._client
        if self._body >= 0:
            client.removeBody(self._body)
        body = load_body(client, arm)
        for joint in self._joints:
            # PyBullet enforces URDF joint limits even under torque control (a
            # stiff constraint; measured: accelerations off by 100% beyond a
            # limit). The arm is simulated without hard stops, so its body has
            # continuous joints (see _load_body); the env watches the limits.
            client.changeDynamics(body, joint, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
            # A call of its own: PyBullet 3.2.7 ignores jointDamping passed together with
            # maxJointVelocity (measured), so one call would not zero a URDF's damping.
            client.changeDynamics(body, joint, maxJointVelocity=_MAX_JOINT_VELOCITY)
        # The default velocity motors would otherwise brake every joint.
        client.setJointMotorControlArray(body, self._joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * N_JOINTS)
        self._body = body
        # Bind the per-step calls once, to pybullet's own functions: BulletClient
        # builds a new partial on every attribute access, and calling through its
        # partial costs about 1.2 us per period more (measured, three calls).
        server = client._client  # BulletClient's physicsClientId
        self._set_torques = functools.partial(
            pybullet.setJointMotorControlArray, body, self._joints, pybullet.TORQUE_CONTROL, physicsClientId=server
        )
        self._step_simulation = functools.partial(pybullet.stepSimulation, physicsClientId=server)
        self._get_joint_states = functools.partial(pybullet.getJointStates, body, self._joints, physicsClientId=server)
        self.arm = arm
        self._mirror = RigidBodyModel(arm)
        self._rotor_inertia = self._mirror.rotor_inertia
        self._has_rotor_inertia = bool(np.any(self._rotor_inertia > 0.0))
        self._aba = functools.partial(pinocchio.aba, self._mirror.pinocchio_model, self._mirror.pinocchio_data)
        self.reset(self._q, self._qd)

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Place the arm at joint angles q (rad) and speeds qd (rad/s), shape (6,)."""
        for j in self._joints:
            self._client.resetJointState(self._body, j, float(q[j]), float(qd[j]))
        self._read_state()

    # -- the hot path ----------------------------------------------------------------
    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply joint torques tau (N m, shape (6,)) for one control period; returns :meth:`state_vector` after it."""
        for _ in range(self.substeps):
            self._set_torques(forces=self._rigid_torque(self._q, self._qd, tau))
            self._step_simulation()
            self._read_state()
        return self._state

    def _rigid_torque(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> list[float]:
        """What PyBullet's rigid links must receive at (q, qd) for the full arm's acceleration (see the module doc)."""
        mirror = self._mirror
        if mirror.has_friction:
            _, taken = mirror.step_acceleration(q, qd, tau, self._physics_dt)
            return (tau - taken).tolist()
        if self._has_rotor_inertia:
            # step_acceleration without friction, inlined: the hot path's largest cost after PyBullet.
            qdd = self._aba(q, qd, tau)
            return (tau - self._rotor_inertia * qdd).tolist()
        return tau.tolist()

    def _read_state(self) -> None:
        # One fresh (12,) array per read; q and qd are views into it.
        self._state = np.array(joint_state_row(self._get_joint_states()))
        self._q = self._state[:N_JOINTS]
        self._qd = self._state[N_JOINTS:]

    def _adopt(self, state: np.ndarray) -> None:
        """Take (q, qd), shape (12,), as read from this plant's body by a :class:`PlantBatch`."""
        self._state = np.array(state)
        self._q = self._state[:N_JOINTS]
        self._qd = self._state[N_JOINTS:]

    def pick_up(self, mass: float, offset: float) -> None:
        """Reload the arm carrying ``mass`` kg at ``offset`` m along the tool axis; the joint state is kept."""
        self.load_arm(self.arm.with_payload(mass, offset))

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """True joint angles (rad) and speeds (rad/s), each shape (6,).

        The arrays are fresh after every step; callers may keep them.
        """
        return self._q, self._qd

    def state_vector(self) -> np.ndarray:
        """True (q, qd) stacked, shape (12,); the arrays of :meth:`joint_state` are views of it."""
        return self._state

    def rigid_inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """PyBullet's own inverse dynamics of the loaded links (N m), shape (6,).

        A diagnostic straight from the simulator: rigid links only, without the
        rotor inertia and friction the plant adds on top.
        """
        client, body = self._diagnostic_body()
        return np.array(
            client.calculateInverseDynamics(body, list(map(float, q)), list(map(float, qd)), list(map(float, qdd)))
        )

    def rigid_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """PyBullet's mass matrix of the loaded links (kg m^2), shape (6, 6); no rotor inertia."""
        client, body = self._diagnostic_body()
        return np.array(client.calculateMassMatrix(body, list(map(float, q))))

    def _diagnostic_body(self) -> tuple[bullet_client.BulletClient, int]:
        """The current arm in a second, never-stepped client whose body ids are never reused.

        PyBullet caches its inverse-dynamics model per body id, and after
        ``removeBody`` a reloaded arm that gets the old id is sometimes served
        the removed body's model (measured on 3.2.7: about 4 reloads in 10; the
        simulation itself integrates the new body correctly). Here no body is
        ever removed, so every id is fresh.
        """
        if self._diagnostics is None:
            self._diagnostics = connect()
            self._diagnostics.setGravity(0.0, 0.0, -GRAVITY)
            self._diagnostics.setPhysicsEngineParameter(enableFileCaching=0)  # see __init__
        if self.arm not in self._diagnostic_bodies:
            self._diagnostic_bodies[self.arm] = load_body(self._diagnostics, self.arm)
        return self._diagnostics, self._diagnostic_bodies[self.arm]

    @property
    def model(self) -> RigidBodyModel:
        """A rigid-body model of exactly the simulated arm (the plant's mirror)."""
        return self._mirror

    # -- teardown ----------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect from the physics server (idempotent)."""
        for client in (self._client, self._diagnostics):
            if client is not None:
                with contextlib.suppress(pybullet.error):
                    client.disconnect()
        self._client = None
        self._diagnostics = None


class PlantBatch:
    """Several plants, each in its own PyBullet client, stepped one control period together.

    A client per arm rather than all arms in one: in one client, stepSimulation
    takes time that grows faster than the number of bodies (docs/performance.md
    has the measurement), and a client of its own keeps each arm's simulation
    exactly that of a single :class:`BulletPlant`.
    The rigid-torque arithmetic of :meth:`BulletPlant.step` runs on (N, 6)
    arrays (element by element, so every arm gets the bits it would get
    alone); PyBullet and pinocchio are called per arm.

    The plants' own cached states go stale while the batch steps them; the
    batch holds the states and hands a plant its state (:meth:`pick_up`)
    before anything reads it.
    """

    def __init__(self, plants: Sequence[BulletPlant]) -> None:
        if not plants:
            raise ValueError("a PlantBatch needs at least one plant")
        if len({p.substeps for p in plants}) != 1:
            raise ValueError("the plants of a PlantBatch must share substeps")
        self.plants = list(plants)
        self.substeps = self.plants[0].substeps
        n = len(self.plants)
        self._rotor_inertia = np.zeros((n, N_JOINTS))
        self._paths: list[str] = [""] * n  # how each arm's rigid torque is computed
        self._calls: list[tuple[Any, Any, Any]] = [(None, None, None)] * n
        self._order = list(range(n))
        for arm in range(n):
            self.refresh(arm)

    def refresh(self, arm: int) -> None:
        """Re-read plant ``arm``'s model after it (re)loaded its arm."""
        plant = self.plants[arm]
        if plant.model.has_friction:
            path = "friction"
        elif plant._has_rotor_inertia:
            path = "rotor"
        else:
            path = "rigid"
        self._paths[arm] = path
        self._calls[arm] = (plant._set_torques, plant._step_simulation, plant._get_joint_states)
        # Zero for arms the ABA skips, so tau - Ia * qdd is tau exactly there.
        self._rotor_inertia[arm] = plant._rotor_inertia if path == "rotor" else 0.0

    def pick_up(self, arm: int, state: np.ndarray, mass: float, offset: float) -> np.ndarray:
        """Plant ``arm`` (true state ``state``, shape (12,)) picks up a payload; returns its state after the reload."""
        plant = self.plants[arm]
        plant._adopt(state)
        plant.pick_up(mass, offset)
        self.refresh(arm)
        return plant.state_vector()

    def step(self, arms: Sequence[int] | np.ndarray, state: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Apply torques tau (N m, shape (n, 6)) to plants ``arms`` (true states ``state``, (n, 12)) for one period.

        Returns:
            The new true states, shape (n, 12), row r for plant ``arms[r]``.
        """
        # Python ints index the lists below at a fraction of numpy integers' cost.
        arm_list = arms.tolist() if isinstance(arms, np.ndarray) else list(arms)
        every = arm_list == self._order  # every arm in order: the batch's own lists and rows, not gathers
        calls = self._calls if every else [self._calls[arm] for arm in arm_list]
        for _ in range(self.substeps):
            rows = []
            for (set_torques, step_simulation, get_joint_states), forces in zip(
                calls, self._rigid_torques(arm_list, every, state, tau), strict=True
            ):
                set_torques(forces=forces)
                step_simulation()
                rows.append(joint_state_row(get_joint_states()))
            state = np.array(rows)
        return state

    def _rigid_torques(self, arms: list[int], every: bool, state: np.ndarray, tau: np.ndarray) -> list[list[float]]:
        """:meth:`BulletPlant._rigid_torque` for ``arms`` (``every``: they are all the batch's, in order), as rows of
        Python floats."""
        qdd = np.zeros(tau.shape)
        frictional = []
        paths, plants = self._paths, self.plants
        for row, arm in enumerate(arms):
            path = paths[arm]
            if path == "rotor":
                qdd[row] = plants[arm]._aba(state[row, :N_JOINTS], state[row, N_JOINTS:], tau[row])
            elif path == "friction":
                frictional.append((row, arm))
        rigid = tau - (self._rotor_inertia if every else self._rotor_inertia[arms]) * qdd
        for row, arm in frictional:
            rigid[row] = plants[arm]._rigid_torque(state[row, :N_JOINTS], state[row, N_JOINTS:], tau[row])
        return rigid.tolist()
