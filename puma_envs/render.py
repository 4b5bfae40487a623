"""The rendered scene: the arm hanging from a ceiling mount above a floor, and an optional ghost of the reference.

Rendering never touches the simulation: the scene lives in a PyBullet client of
its own, and its two bodies are posed kinematically (joint angles set, nothing
stepped) from the plant's joint angles and the reference. ``rgb_array`` frames
come from PyBullet's software renderer (headless, deterministic); ``human``
opens the scene in PyBullet's GUI, with its debug panels off and the same camera.

The software renderer draws every surface opaque, so the ghost's translucency
is composited: the scene is drawn with and without the ghost, and where the
segmentation buffer says the ghost is in front, the two are blended with
:data:`GHOST_ALPHA`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from puma_envs.bullet import connect, pybullet
from puma_envs.constants import N_JOINTS
from puma_envs.model import PAPER_ARM, ArmParameters
from puma_envs.plant import load_body

ARM_REACH = 0.92
"""Distance (m) from the shoulder to the farthest tool point: upper arm 0.432 + forearm 0.432
+ wrist 0.056 (Corke's Puma560 geometry, the model's MDH rows), rounded up."""

FLOOR_Z = -1.0
"""Height of the floor (m), in the arm's base frame: just below its reach when hanging."""

MOUNT_HALF_EXTENTS = (0.2, 0.2, 0.025)
"""Half sizes (m) of the ceiling plate the base hangs from."""

MOUNT_POST = 0.3
"""Length (m) of the post from the plate down to the base (joint 1's axis)."""

_HIDDEN_Z = -50.0
"""Height (m) a hidden ghost is moved to: far below the floor, out of the camera's view."""

GHOST_RGBA = (0.25, 0.55, 1.0)
"""The reference ghost's colour."""

GHOST_ALPHA = 0.4
"""The ghost's opacity in composited frames."""


@dataclass(frozen=True)
class Camera:
    """Where the scene is seen from (PyBullet's yaw/pitch/distance convention; degrees and metres).

    The defaults frame the whole workspace: a sphere of :data:`ARM_REACH` around the
    shoulder, between the mount and the floor.
    """

    target: tuple[float, float, float] = (0.1, 0.1, -0.35)
    distance: float = 1.9
    yaw: float = 125.0
    pitch: float = -12.0
    fov: float = 55.0
    width: int = 480
    height: int = 360


class Scene:
    """The arm, its ceiling mount, a floor and (optionally) a ghost arm at the reference pose.

    Args:
        arm: The arm whose shape is drawn (its visuals depend on its geometry only).
        gui: Show the scene in PyBullet's GUI (``render_mode="human"``).
        ghost: Draw a translucent arm at the reference pose.
        camera: The view.
    """

    def __init__(
        self, arm: ArmParameters = PAPER_ARM, gui: bool = False, ghost: bool = True, camera: Camera | None = None
    ) -> None:
        self.camera = camera or Camera()
        self._client = connect(pybullet.GUI if gui else pybullet.DIRECT)
        client = self._client
        client.setPhysicsEngineParameter(enableFileCaching=0)  # see BulletPlant: in-memory URDFs share paths
        if gui:
            for flag in (
                pybullet.COV_ENABLE_GUI,
                pybullet.COV_ENABLE_RGB_BUFFER_PREVIEW,
                pybullet.COV_ENABLE_DEPTH_BUFFER_PREVIEW,
                pybullet.COV_ENABLE_SEGMENTATION_MARK_PREVIEW,
            ):
                client.configureDebugVisualizer(flag, 0)
            c = self.camera
            client.resetDebugVisualizerCamera(c.distance, c.yaw, c.pitch, list(c.target))
        floor = client.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[1.6, 1.6, 0.01], rgbaColor=[0.82, 0.82, 0.80, 1.0]
        )
        client.createMultiBody(baseVisualShapeIndex=floor, basePosition=[0.0, 0.0, FLOOR_Z - 0.01])
        plate = client.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=list(MOUNT_HALF_EXTENTS), rgbaColor=[0.35, 0.35, 0.38, 1.0]
        )
        post = client.createVisualShape(
            pybullet.GEOM_CYLINDER, radius=0.07, length=MOUNT_POST, rgbaColor=[0.3, 0.3, 0.32, 1.0]
        )
        z = MOUNT_HALF_EXTENTS[2]
        client.createMultiBody(baseVisualShapeIndex=plate, basePosition=[0.0, 0.0, MOUNT_POST + z])
        client.createMultiBody(baseVisualShapeIndex=post, basePosition=[0.0, 0.0, MOUNT_POST / 2])
        self._arm = load_body(client, arm, visuals=True, pedestal=False)
        self._ghost: int | None = None
        if ghost:
            self._ghost = load_body(client, arm, visuals=True, pedestal=False)
            for link in range(-1, N_JOINTS):
                client.changeVisualShape(self._ghost, link, rgbaColor=[*GHOST_RGBA, GHOST_ALPHA if gui else 1.0])
        self._view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(self.camera.target),
            distance=self.camera.distance,
            yaw=self.camera.yaw,
            pitch=self.camera.pitch,
            roll=0.0,
            upAxisIndex=2,
        )
        aspect = self.camera.width / self.camera.height
        self._projection = client.computeProjectionMatrixFOV(self.camera.fov, aspect, 0.05, 10.0)

    @property
    def has_ghost(self) -> bool:
        return self._ghost is not None

    def pose(self, q: np.ndarray, q_ref: np.ndarray | None = None) -> None:
        """Set the arm to ``q`` and the ghost to ``q_ref`` (rad, shape (6,)); a ghost without ``q_ref`` is hidden."""
        self._set_joints(self._arm, q)
        if self._ghost is not None:
            self._show_ghost(q_ref is not None)
            if q_ref is not None:
                self._set_joints(self._ghost, q_ref)

    def _set_joints(self, body: int, q: np.ndarray) -> None:
        for j in range(N_JOINTS):
            self._client.resetJointState(body, j, float(q[j]))

    def _show_ghost(self, shown: bool) -> None:
        """The ghost at the base, or out of sight far below the floor."""
        assert self._ghost is not None  # called only for a scene with a ghost
        self._client.resetBasePositionAndOrientation(self._ghost, [0.0, 0.0, 0.0 if shown else _HIDDEN_Z], [0, 0, 0, 1])

    def _draw(self) -> tuple[np.ndarray, np.ndarray]:
        c = self.camera
        _, _, rgba, _, seg = self._client.getCameraImage(
            c.width,
            c.height,
            viewMatrix=self._view,
            projectionMatrix=self._projection,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)[:, :, :3]
        return rgb, np.asarray(seg).reshape(c.height, c.width)

    def rgb(self) -> np.ndarray:
        """The current frame, uint8 (height, width, 3), the ghost blended in at :data:`GHOST_ALPHA`."""
        frame, seg = self._draw()
        if self._ghost is None:
            return frame.copy()
        # The segmentation value holds the body id in its low 24 bits (link index above them).
        in_front = (seg >= 0) & ((seg & ((1 << 24) - 1)) == self._ghost)
        if not in_front.any():
            return frame.copy()
        # It is drawn, so it is shown: hide it for the view behind it, then put it back.
        self._show_ghost(False)
        behind, _ = self._draw()
        self._show_ghost(True)
        blended = behind.astype(np.float64)
        blended[in_front] = GHOST_ALPHA * frame[in_front] + (1.0 - GHOST_ALPHA) * behind[in_front]
        return np.rint(blended).astype(np.uint8)

    def close(self) -> None:
        """Disconnect (idempotent)."""
        if self._client is not None:
            with contextlib.suppress(pybullet.error):
                self._client.disconnect()
            self._client = None  # type: ignore[assignment]
