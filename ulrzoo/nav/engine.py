"""The world on MuJoCo: RGB frames and per-pixel class labels from one camera pose, headless.

MuJoCo renders offscreen through EGL (Mesa llvmpipe on a CPU-only machine); ``MUJOCO_GL`` is set to
``egl`` unless the caller chose a backend. The segmentation pass gives each pixel its geom id, which
``World.geom_classes`` maps to the paper's classes (no geom, i.e. open space, is background).

The model, its data and one renderer per image size are built once per world and reused for every frame:
only the camera pose changes between frames.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")   # must precede the import; osmesa also works where installed

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ulrzoo.nav.world import World  # noqa: E402

BACKGROUND = 0


def camera_quat(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """MuJoCo camera orientation (w, x, y, z) looking along heading ``yaw`` (0 = +x, CCW) tilted by ``pitch``
    (negative: down). A MuJoCo camera looks along its -z axis with +x to the right and +y up."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.cross(right, fwd)
    mat = np.stack([right, up, -fwd], axis=1)   # columns: the camera's x, y, z axes in world coordinates
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


class Scene:
    """A world loaded into MuJoCo: ``render(x, y, yaw, size)`` -> (RGB uint8 (S,S,3), labels uint8 (S,S))."""

    def __init__(self, world: World, camera_height: float = 0.8, pitch_deg: float = -15.0, fovy_deg: float = 90.0):
        self.world = world
        self.model = mujoco.MjModel.from_xml_string(world.to_mjcf(), assets=world.textures())
        self.data = mujoco.MjData(self.model)
        self.camera_height, self.pitch_deg = float(camera_height), float(pitch_deg)
        self.model.cam_fovy[0] = float(fovy_deg)
        self.geom_class = world.geom_classes.astype(np.uint8)
        if len(self.geom_class) != self.model.ngeom:
            raise RuntimeError(f"Scene: {self.model.ngeom} geoms in the engine, {len(self.geom_class)} classes")
        self._renderers: dict[int, mujoco.Renderer] = {}

    def _renderer(self, size: int) -> mujoco.Renderer:
        if size not in self._renderers:
            self._renderers[size] = mujoco.Renderer(self.model, size, size)
        return self._renderers[size]

    def place_camera(self, x: float, y: float, yaw_deg: float) -> None:
        self.model.cam_pos[0] = (x, y, self.camera_height)
        self.model.cam_quat[0] = camera_quat(yaw_deg, self.pitch_deg)
        # cam_xpos / cam_xmat from the new pose (a static world: no dynamics to compute)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def depth_mm(self, x: float, y: float, yaw_deg: float, size: int) -> np.ndarray:
        """Depth (S,S) uint16 millimetres along the optical axis (as an RGB-D sensor reports it)."""
        self.place_camera(x, y, yaw_deg)
        r = self._renderer(int(size))
        r.enable_depth_rendering()
        r.update_scene(self.data, camera="eye")
        depth = r.render()
        r.disable_depth_rendering()
        return np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)

    def render(self, x: float, y: float, yaw_deg: float, size: int, rgb: bool = True,
               labels: bool = True) -> tuple[np.ndarray | None, np.ndarray | None]:
        self.place_camera(x, y, yaw_deg)
        r = self._renderer(int(size))
        image = seg = None
        if rgb:
            r.disable_segmentation_rendering()
            r.update_scene(self.data, camera="eye")
            image = r.render().copy()
        if labels:
            r.enable_segmentation_rendering()
            r.update_scene(self.data, camera="eye")
            ids = r.render()
            seg = self.labels_of(ids)
            r.disable_segmentation_rendering()
        return image, seg

    def labels_of(self, ids: np.ndarray) -> np.ndarray:
        """(S,S,2) segmentation output (object id, object type) -> paper class ids (S,S) uint8."""
        obj, kind = ids[..., 0], ids[..., 1]
        out = np.full(obj.shape, BACKGROUND, dtype=np.uint8)
        is_geom = (kind == int(mujoco.mjtObj.mjOBJ_GEOM)) & (obj >= 0)
        out[is_geom] = self.geom_class[obj[is_geom]]
        return out

    def ray_geom(self, x: float, y: float, yaw_deg: float, u: float, v: float) -> int:
        """The geom the engine's ray caster (mj_ray, geometry only, no rendering) hits through the image point
        (u, v) in [-1, 1] (right, up) of the camera at this pose; -1 for none."""
        self.place_camera(x, y, yaw_deg)
        mat = self.data.cam_xmat[0].reshape(3, 3)
        t = math.tan(math.radians(self.model.cam_fovy[0]) / 2)
        direction = mat @ np.array([u * t, v * t, -1.0])   # square image: the same tangent both ways
        geomid = np.array([-1], dtype=np.int32)
        mujoco.mj_ray(self.model, self.data, self.data.cam_xpos[0], direction / np.linalg.norm(direction),
                      None, 1, -1, geomid)
        return int(geomid[0])

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
