"""A second engine, defined only here, plugs into navigation through the settings alone.

``RayCastEngine`` is a TEST DOUBLE, not a simulator anyone should train on: a tiny numpy ray caster over the
world's boxes and the floor plane (flat colours: a box's RGBA or its material texture's mean colour, one
brightness per face axis; no lights, no textures, no antialiasing). It implements the Engine protocol from the
world description alone, which shows that world.py holds no MuJoCo and that episode, robot, scoring and
simworld ask nothing beyond the protocol. It is selected with ``engine._target_=<this module>.RayCastEngine``:
no file outside this one knows it.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.classes import CLASS_INDEX
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.engine import BACKGROUND, Camera, Engine, Footprints, Hit, Pose, make_engine
from ulrzoo.nav.episode import run_episode
from ulrzoo.nav.segmenter import OracleSegmenter
from ulrzoo.nav.simworld import random_pose
from ulrzoo.nav.world import World, build_world

TOY = f"engine._target_={__name__}.RayCastEngine"
TINY = ["world.rooms=[1,1]", "world.extra_furniture=[1,2]", "protocol.world_seed=2", "render.oracle_size=32"]


class RayCastEngine:
    """Test double: the Engine protocol by ray casting the world's boxes (see the module docstring)."""

    name = "raycast-toy"
    built: list[RayCastEngine] = []   # every instance, so that a test can tell this engine ran

    def __init__(self, world: World, camera: Camera, shade: bool = True) -> None:
        self.world, self.camera, self.shade = world, camera, shade
        boxes = world.boxes
        self.lo = np.array([np.subtract(b.centre, b.half) for b in boxes], dtype=float).reshape(-1, 3)
        self.hi = np.array([np.add(b.centre, b.half) for b in boxes], dtype=float).reshape(-1, 3)
        self.label = np.array([CLASS_INDEX[b.cls] for b in boxes], dtype=np.uint8)
        textures = {m: np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), float).mean((0, 1))
                    for m, png in world.textures().items()}
        self.colour = np.array([textures[b.material] if b.material else np.asarray(b.rgba[:3]) * 255 for b in boxes],
                               dtype=float).reshape(-1, 3)
        self.floor_colour = textures["floor"]
        self.floor = world.bounds.grown(1.0)   # the plane's extent (as MuJoCo's: the house and 1 m around it)
        self._footprints = Footprints(world)
        self.renders = 0
        RayCastEngine.built.append(self)

    def _cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance (M,), label (M,), colour (M,3)) of the first surface along each unit direction (M,3)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(dirs == 0, 1e-12, dirs)
            t1 = (self.lo[None] - origin) * inv[:, None]   # (M, N, 3) slab entries and exits
            t2 = (self.hi[None] - origin) * inv[:, None]
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        t_in, t_out = near.max(-1), far.min(-1)
        t_box = np.where((t_in <= t_out) & (t_in > 1e-9), t_in, np.inf)
        best = t_box.argmin(1) if t_box.shape[1] else np.zeros(len(dirs), int)
        t = t_box[np.arange(len(dirs)), best] if t_box.shape[1] else np.full(len(dirs), np.inf)
        label = np.where(np.isfinite(t), self.label[best] if len(self.label) else BACKGROUND, BACKGROUND)
        colour = self.colour[best] if len(self.colour) else np.zeros((len(dirs), 3))
        if self.shade:   # the face hit: the axis whose slab entry is the last one
            colour = colour * np.array([0.85, 0.7, 1.0])[near[np.arange(len(dirs)), best].argmax(-1)][:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
        fx, fy = origin[0] + t_floor * dirs[:, 0], origin[1] + t_floor * dirs[:, 1]
        on_floor = np.isfinite(t_floor) & (t_floor < t) & (fx >= self.floor.x0) & (fx <= self.floor.x1) \
            & (fy >= self.floor.y0) & (fy <= self.floor.y1)
        t = np.where(on_floor, t_floor, t)
        label = np.where(on_floor, CLASS_INDEX["floor"], label).astype(np.uint8)
        colour = np.where(on_floor[:, None], self.floor_colour, np.where(np.isfinite(t)[:, None], colour, 0.0))
        return t, label, colour

    # --- the Engine protocol ------------------------------------------------------------------------
    def render(self, pose: Pose, size: int, rgb: bool = True, labels: bool = True):
        origin, dirs = self.camera.pixel_rays(pose, int(size))
        _, label, colour = self._cast(origin, dirs.reshape(-1, 3))
        self.renders += 1
        image = np.clip(colour, 0, 255).round().astype(np.uint8).reshape(size, size, 3) if rgb else None
        return image, label.reshape(size, size) if labels else None

    def depth_mm(self, pose: Pose, size: int) -> np.ndarray:
        origin, dirs = self.camera.pixel_rays(pose, int(size))
        t, _, _ = self._cast(origin, dirs.reshape(-1, 3))
        depth = t * (dirs.reshape(-1, 3) @ self.camera.axes(pose)[2])   # along the optical axis
        return np.clip(np.round(np.nan_to_num(depth, posinf=0.0) * 1000), 0, 65535).astype(np.uint16).reshape(size, size)

    def ray(self, origin, direction) -> Hit:
        d = np.asarray(direction, float)
        t, label, _ = self._cast(np.asarray(origin, float), (d / np.linalg.norm(d))[None])
        return Hit(float(t[0]), int(label[0]))

    def collides(self, x: float, y: float, radius: float) -> bool:
        return self._footprints.collides(x, y, radius)

    def close(self) -> None:
        pass


class NotAnEngine:
    """Renders nothing: a class the settings must refuse as an engine."""

    def __init__(self, world, camera) -> None:
        self.world = world


def test_the_toy_engine_is_an_engine_chosen_by_the_settings_alone():
    cfg = load_nav_config([*TINY, TOY, "+engine.shade=false"])
    world = build_world(cfg.world, 2, 0)
    engine = make_engine(cfg, world)
    assert isinstance(engine, RayCastEngine) and isinstance(engine, Engine) and not engine.shade
    rgb, labels = engine.render(Pose(*world.corridor.centre, 0.0), 24)
    assert rgb.shape == (24, 24, 3) and rgb.dtype == np.uint8 and labels.shape == (24, 24)
    assert {CLASS_INDEX["floor"], CLASS_INDEX["wall"]} <= set(np.unique(labels).tolist())
    assert engine.depth_mm(Pose(*world.corridor.centre, 0.0), 8).max() > 0
    x, y = world.corridor.centre                      # straight down: the floor, 0.8 m below a camera-height ray
    assert engine.ray((x, y, 0.8), (0, 0, -1)) == Hit(pytest.approx(0.8), CLASS_INDEX["floor"])
    with pytest.raises(ConfigError, match="takes no argument 'gamma'"):
        load_nav_config([TOY, "+engine.gamma=2"])
    with pytest.raises(ConfigError, match="not an ulrzoo.nav.engine.Engine .no render, depth_mm, ray, collides"):
        load_nav_config([f"engine._target_={__name__}.NotAnEngine"])


def test_an_episode_runs_on_the_toy_engine_through_the_protocol():
    cfg = load_nav_config([*TINY, TOY, "algorithm.max_steps=120"])
    before = len(RayCastEngine.built)
    ep = run_episode(OracleSegmenter(32), cfg, "chair", "room", 0)
    r = ep.record
    built = RayCastEngine.built[before:]   # the feasibility check's (one per redraw or rehang) and the episode's
    engine = built[-1]
    assert built and all(isinstance(e, RayCastEngine) for e in built)
    # every frame the oracle saw came from the toy (and the success viewpoints, from the feasibility check's)
    assert engine.renders >= r["frames_segmented"] >= 10 and r["steps"] <= 120
    assert sum(e.renders for e in built[:-1]) > 0 and r["success_viewpoints"] > 0
    last = ep.outcome.looks[-1].truth
    assert r["final_target_fraction"]["truth"] == pytest.approx((last == CLASS_INDEX["chair"]).mean())
    assert r["success"] == (r["final_target_fraction"]["truth"] >= 0.4)
    assert r["success"] and r["stop_reason"] == "found" and 0 < r["spl"] <= 1   # its labels suffice for Algorithm 1


def test_the_toy_and_mujoco_label_the_same_world_alike():
    """Two engines, one world description: the labels of the same poses agree but for edge pixels (MuJoCo
    rasterises triangles, the toy samples pixel centres)."""
    cfg = load_nav_config()
    world = build_world(cfg.world, 0, 0)
    mujoco_engine, toy = make_engine(cfg, world), make_engine(load_nav_config([TOY]), world)
    rng = np.random.default_rng(0)
    agree = []
    for _ in range(4):
        pose = Pose(*random_pose(world, rng, radius=0.2))
        agree.append((mujoco_engine.render(pose, 32, rgb=False)[1] == toy.render(pose, 32, rgb=False)[1]).mean())
        # the range checks agree too: the same wall at the same distance
        a = math.radians(pose.yaw)
        origin, direction = (pose.x, pose.y, 0.3), (math.cos(a), math.sin(a), 0.0)
        assert mujoco_engine.ray(origin, direction).distance == pytest.approx(toy.ray(origin, direction).distance,
                                                                              abs=1e-4)
    mujoco_engine.close()
    assert min(agree) >= 0.95, agree
