"""The navigation engine on MuJoCo (the default ``engine``): RGB frames and per-pixel class labels, headless.

All MJCF lives here: :func:`world_mjcf` turns the plain-data :class:`~ulrzoo.nav.world.World` into a model
(a textured floor plane, one box geom per ``World.boxes`` entry, a light over every room, one camera that is
moved per frame). MuJoCo renders offscreen through EGL (Mesa llvmpipe on a CPU-only machine); ``MUJOCO_GL`` is
set to ``egl`` unless the caller chose a backend. The segmentation pass gives each pixel its geom id, which
:func:`geom_classes` maps to the paper's classes (no geom, i.e. open space, is background); ``mj_ray`` answers
:meth:`MujocoEngine.ray` from the model's geometry, without rendering.

The model, its data and one renderer per image size are built once per world and reused for every frame:
only the camera pose changes between frames.
"""

from __future__ import annotations

import importlib.util
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")   # must precede the import; osmesa also works where installed

# Mesa's llvmpipe (EGL without a GPU) loads the system libLLVM when the first renderer is made; importing triton
# (torch's compiler, pulled in by torch._dynamo: torchvision.ops, torch.export, ...) after that segfaults the
# process, its own LLVM clashing with Mesa's. Loaded first, both work (tests/nav/test_mujoco_engine.py).
if importlib.util.find_spec("triton") is not None:
    import triton  # noqa: E402, F401

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ulrzoo.data.classes import CLASS_INDEX  # noqa: E402
from ulrzoo.nav.engine import BACKGROUND, Camera, Footprints, Hit, Pose  # noqa: E402
from ulrzoo.nav.world import World  # noqa: E402


def world_mjcf(world: World) -> str:
    """The MJCF of a world: textured floor plane, boxes, ceiling lights, one camera moved per frame."""
    b = world.bounds
    cx, cy = b.centre
    sx, sy = (b.x1 - b.x0) / 2 + 1, (b.y1 - b.y0) / 2 + 1
    lines = [
        '<mujoco model="ulrzoo-nav">',
        '  <visual><quality shadowsize="0" offsamples="0"/><global offwidth="512" offheight="512"/>'
        # the near clip plane at 0.1% of the model's extent (MuJoCo's default 1% is 17 cm in a 4-room house:
        # a robot against a wall saw through it at the frame's corners)
        '<map znear="0.001"/>'
        '<headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/></visual>',
        "  <asset>",
        *(f'    <texture name="{m}" type="2d" file="{m}.png"/>' for m in world.materials),
        *(f'    <material name="{m}" texture="{m}" texrepeat="1 1" texuniform="true"/>' for m in world.materials),
        "  </asset>",
        "  <worldbody>",
        f'    <geom name="floor" type="plane" pos="{cx:.3f} {cy:.3f} 0" size="{sx:.3f} {sy:.3f} 0.1" material="floor"/>',
    ]
    for i, box in enumerate(world.boxes):
        look = f'material="{box.material}"' if box.material else 'rgba="{:.3f} {:.3f} {:.3f} {:.3f}"'.format(*box.rgba)
        lines.append('    <geom name="g{}_{}" type="box" pos="{:.4f} {:.4f} {:.4f}" size="{:.4f} {:.4f} {:.4f}" {}/>'
                     .format(i, box.cls, *box.centre, *box.half, look))
    for r in [world.corridor, *world.rooms]:
        x, y = r.centre
        lines.append(f'    <light pos="{x:.3f} {y:.3f} {world.wall_height - 0.1:.3f}" dir="0 0 -1" directional="false" '
                     'castshadow="false" diffuse="0.45 0.45 0.42" attenuation="1 0.05 0.02"/>')
    lines += ['    <camera name="eye" pos="0 0 1" quat="1 0 0 0" fovy="90"/>', "  </worldbody>", "</mujoco>"]
    return "\n".join(lines)


def world_assets(world: World) -> dict[str, bytes]:
    """The files :func:`world_mjcf` names: ``<material>.png`` -> PNG bytes."""
    return {f"{name}.png": png for name, png in world.textures().items()}


def geom_classes(world: World) -> np.ndarray:
    """Paper class id of each geom id of :func:`world_mjcf` (geom 0 is the floor plane, then the boxes in order)."""
    return np.array([CLASS_INDEX["floor"]] + [CLASS_INDEX[b.cls] for b in world.boxes], dtype=np.int64)


def camera_quat(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """MuJoCo camera orientation (w, x, y, z) looking along heading ``yaw`` (0 = +x, CCW) tilted by ``pitch``
    (negative: down). A MuJoCo camera looks along its -z axis with +x to the right and +y up."""
    right, up, fwd = Camera(pitch_deg=pitch_deg).axes(Pose(0.0, 0.0, yaw_deg))
    mat = np.stack([right, up, -fwd], axis=1)   # columns: the camera's x, y, z axes in world coordinates
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


class MujocoEngine:
    """A world loaded into MuJoCo (an :class:`ulrzoo.nav.engine.Engine`)."""

    name = "mujoco"

    def __init__(self, world: World, camera: Camera | None = None) -> None:
        self.world, self.camera = world, camera or Camera()
        self.model = mujoco.MjModel.from_xml_string(world_mjcf(world), assets=world_assets(world))
        self.data = mujoco.MjData(self.model)
        self.model.cam_fovy[0] = float(self.camera.fovy_deg)
        self.geom_class = geom_classes(world).astype(np.uint8)
        if len(self.geom_class) != self.model.ngeom:
            raise RuntimeError(f"MujocoEngine: {self.model.ngeom} geoms in the model, {len(self.geom_class)} classes")
        mujoco.mj_kinematics(self.model, self.data)   # geom poses for mj_ray before any frame is rendered
        self._footprints = Footprints(world)
        self._renderers: dict[int, mujoco.Renderer] = {}

    def _renderer(self, size: int) -> mujoco.Renderer:
        if size not in self._renderers:
            self._renderers[size] = mujoco.Renderer(self.model, size, size)
        return self._renderers[size]

    def place_camera(self, pose: Pose) -> None:
        self.model.cam_pos[0] = (pose.x, pose.y, self.camera.height)
        self.model.cam_quat[0] = camera_quat(pose.yaw, self.camera.pitch_deg)
        # cam_xpos / cam_xmat from the new pose (a static world: no dynamics to compute)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    # --- the Engine protocol ------------------------------------------------------------------------
    def render(self, pose: Pose, size: int, rgb: bool = True,
               labels: bool = True) -> tuple[np.ndarray | None, np.ndarray | None]:
        self.place_camera(pose)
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

    def depth_mm(self, pose: Pose, size: int) -> np.ndarray:
        """Depth (S,S) uint16 millimetres along the optical axis (as an RGB-D sensor reports it)."""
        self.place_camera(pose)
        r = self._renderer(int(size))
        r.enable_depth_rendering()
        r.update_scene(self.data, camera="eye")
        depth = r.render()
        r.disable_depth_rendering()
        return np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)

    def ray(self, origin, direction) -> Hit:
        """mj_ray: the first geom along the ray from ``origin`` (3,) along ``direction`` (3,), every geom group."""
        d = np.asarray(direction, dtype=float)
        geom = np.array([-1], dtype=np.int32)
        dist = mujoco.mj_ray(self.model, self.data, np.asarray(origin, dtype=float), d / np.linalg.norm(d),
                             None, 1, -1, geom)
        if dist < 0 or geom[0] < 0:
            return Hit(math.inf, BACKGROUND)
        return Hit(float(dist), int(self.geom_class[geom[0]]))

    def collides(self, x: float, y: float, radius: float) -> bool:
        return self._footprints.collides(x, y, radius)

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    # --- MuJoCo's own ------------------------------------------------------------------------------
    def labels_of(self, ids: np.ndarray) -> np.ndarray:
        """(S,S,2) segmentation output (object id, object type) -> paper class ids (S,S) uint8."""
        obj, kind = ids[..., 0], ids[..., 1]
        out = np.full(obj.shape, BACKGROUND, dtype=np.uint8)
        is_geom = (kind == int(mujoco.mjtObj.mjOBJ_GEOM)) & (obj >= 0)
        out[is_geom] = self.geom_class[obj[is_geom]]
        return out

    def ray_geom(self, pose: Pose, u: float, v: float) -> int:
        """The geom mj_ray hits through the image point (u, v) in [-1, 1] (right, up) of the camera at ``pose``
        (-1 for none), the ray taken from MuJoCo's own camera frame."""
        self.place_camera(pose)
        mat = self.data.cam_xmat[0].reshape(3, 3)
        t = math.tan(math.radians(self.model.cam_fovy[0]) / 2)
        direction = mat @ np.array([u * t, v * t, -1.0])   # square image: the same tangent both ways
        geomid = np.array([-1], dtype=np.int32)
        mujoco.mj_ray(self.model, self.data, self.data.cam_xpos[0], direction / np.linalg.norm(direction),
                      None, 1, -1, geomid)
        return int(geomid[0])
