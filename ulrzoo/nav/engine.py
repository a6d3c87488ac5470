"""The navigation engine protocol: what episode, robot, scoring and simworld may ask of a simulator.

An :class:`Engine` is built on a :class:`~ulrzoo.nav.world.World` (plain data: boxes with a paper class
each, materials, rooms, doors) and the robot's :class:`Camera`, and answers four questions:

- ``render(pose, size)`` -> (RGB uint8 (S,S,3), labels uint8 (S,S)): the camera's view at a robot pose and
  its per-pixel paper class ids (0, background, where nothing is hit);
- ``depth_mm(pose, size)`` -> uint16 (S,S): depth along the optical axis in millimetres (data=simworld);
- ``ray(origin, direction)`` -> :class:`Hit`: the distance to the first surface along a ray and its class
  (range checks, and the tests' check of the labels against the geometry);
- ``collides(x, y, radius)``: whether the robot's circular footprint at (x, y) overlaps anything solid.

Which engine runs is the ``engine`` node of the navigation settings (conf/nav/default.yaml):
``engine._target_`` names the class, built as ``Class(world=..., camera=..., **other keys of the node)``
by :func:`make_engine`. MuJoCo (:mod:`ulrzoo.nav.mujoco_engine`) is the default; a class defined anywhere
importable (a test file included) plugs in with ``engine._target_=module.Class``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.world import Rect, World, circle_hits

BACKGROUND = 0   # the paper's class of "nothing hit" (open space, beyond the house)


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float   # degrees, 0 = +x, counter-clockwise


@dataclass(frozen=True)
class Camera:
    """The robot's head camera: height above the floor (m), pitch (degrees, negative: down) and the field of
    view (degrees, the same both ways: frames are square). A pinhole looking along the robot's heading."""

    height: float = 0.8
    pitch_deg: float = -15.0
    fovy_deg: float = 90.0

    @classmethod
    def of(cls, robot_cfg) -> Camera:
        """The camera of the ``robot`` node of the navigation settings."""
        return cls(float(robot_cfg.camera_height), float(robot_cfg.camera_pitch_deg), float(robot_cfg.fovy_deg))

    def position(self, pose: Pose) -> np.ndarray:
        return np.array([pose.x, pose.y, self.height], dtype=float)

    def axes(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors in world coordinates at ``pose``."""
        yaw, pitch = math.radians(pose.yaw), math.radians(self.pitch_deg)
        fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
        return right, np.cross(right, fwd), fwd

    def ray_through(self, pose: Pose, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
        """(origin, unit direction) of the ray through the image point (u, v) in [-1, 1] (right, up)."""
        right, up, fwd = self.axes(pose)
        t = math.tan(math.radians(self.fovy_deg) / 2)
        d = fwd + u * t * right + v * t * up
        return self.position(pose), d / np.linalg.norm(d)

    def pixel_rays(self, pose: Pose, size: int) -> tuple[np.ndarray, np.ndarray]:
        """(origin (3,), unit directions (S, S, 3)) through the centres of an S x S image's pixels (row 0 at
        the top)."""
        right, up, fwd = self.axes(pose)
        t = math.tan(math.radians(self.fovy_deg) / 2)
        c = (np.arange(size) + 0.5) / size * 2 - 1
        u, v = c[None, :], -c[:, None]
        d = fwd + (u * t)[..., None] * right + (v * t)[..., None] * up
        return self.position(pose), d / np.linalg.norm(d, axis=-1, keepdims=True)


class Hit(NamedTuple):
    """The first surface along a ray: its distance (m; ``math.inf`` for none) and paper class id."""

    distance: float
    label: int


@runtime_checkable
class Engine(Protocol):
    """A simulator of a :class:`World` (see the module docstring); built as ``Class(world=, camera=, ...)``."""

    name: ClassVar[str]   # recorded with what it rendered (simworld's manifest)
    world: World
    camera: Camera

    def render(self, pose: Pose, size: int, rgb: bool = True,
               labels: bool = True) -> tuple[np.ndarray | None, np.ndarray | None]: ...
    def depth_mm(self, pose: Pose, size: int) -> np.ndarray: ...
    def ray(self, origin, direction) -> Hit: ...
    def collides(self, x: float, y: float, radius: float) -> bool: ...
    def close(self) -> None: ...


class Footprints:
    """``collides`` on the world's own floor footprints (walls and furniture are axis-aligned boxes standing on
    the floor, so a circle against their rectangles is exact). An engine may reuse it or ask its physics."""

    def __init__(self, world: World) -> None:
        self.obstacles: list[Rect] = world.obstacles()

    def collides(self, x: float, y: float, radius: float) -> bool:
        return any(circle_hits(x, y, radius, r) for r in self.obstacles)


def engine_target(cfg) -> str:
    """The class path the settings' ``engine`` node names (ConfigError when it names none)."""
    node = cfg.get("engine") if hasattr(cfg, "get") else None
    target = node.get("_target_") if hasattr(node, "get") else None
    if not target:
        raise ConfigError(f"nav: engine={node!r}: the engine is a node with a _target_ (the class), e.g. "
                          "engine._target_=ulrzoo.nav.mujoco_engine.MujocoEngine")
    return str(target)


def make_engine(cfg, world: World) -> Engine:
    """The engine of the navigation settings ``cfg`` (its ``engine`` node, built with Hydra's instantiate) on
    ``world``, with the camera of ``cfg.robot``."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    target = engine_target(cfg)
    try:   # a partial first: the world and camera are objects, which instantiate would turn into configs
        build = instantiate(cfg.engine, _partial_=True)
    except InstantiationException as err:
        raise ConfigError(f"nav: engine._target_={target}: could not build the engine: {err}") from None
    engine = build(world=world, camera=Camera.of(cfg.robot))
    if not isinstance(engine, Engine):
        missing = [m for m in ("name", "world", "camera", "render", "depth_mm", "ray", "collides", "close")
                   if not hasattr(engine, m)]
        raise ConfigError(f"nav: engine._target_={target} is not an ulrzoo.nav.engine.Engine (missing: "
                          f"{', '.join(missing)})")
    return engine

