"""The simulated robot: never through a wall (checked with the engine's ray caster), bad starts refused,
only the ULR frame leaves capture() in privacy mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.engine import Engine, make_engine
from ulrzoo.nav.robot import Pose, SimRobot
from ulrzoo.nav.world import build_world

CFG = load_nav_config()


def wall_distance(engine: Engine, x: float, y: float) -> float:
    """Shortest horizontal distance from (x, y) to any geom at 0.3 m height, over 72 directions (the engine's
    ray caster: mj_ray for MuJoCo)."""
    return min(engine.ray((x, y, 0.3), (math.cos(a), math.sin(a), 0.0)).distance
               for a in np.linspace(0, 2 * math.pi, 72, endpoint=False))


def test_driving_into_walls_never_passes_through_them():
    world = build_world(CFG.world, plan_seed=1, layout_seed=0, absent=("sofa", "chair", "table", "bed", "tv",
                                                                      "furniture", "objects"))
    engine = make_engine(CFG, world)
    rng = np.random.default_rng(0)
    starts = [(*world.corridor.centre, 0.0)] + [(*r.centre, 0.0) for r in world.rooms]
    for x, y, _ in starts:
        robot = SimRobot(engine, Pose(x, y, float(rng.uniform(0, 360))), 16, lambda im: im[:16, :16], radius=0.2)
        region = world.region_of(x, y)
        for _ in range(40):
            robot.rotate(float(rng.uniform(-180, 180)))
            robot.forward(float(rng.uniform(0.2, 3.0)))
            p = robot.pose()
            assert wall_distance(engine, p.x, p.y) >= 0.2 - 1e-6
            here = world.region_of(p.x, p.y)
            assert here is not None
            if here != region:   # a change of region only through a door
                assert region == -1 or here == -1
            region = here
        assert robot.odometry.collisions > 0      # the walls were hit, and held
    assert wall_distance(engine, *world.corridor.centre) < 1.0   # the ray caster sees the corridor's walls
    engine.close()


def test_bad_start_poses_are_refused_with_one_clear_error():
    world = build_world(CFG.world, 0, 0)
    engine = make_engine(CFG, world)
    sofa = next(p for p in world.pieces if p.cls == "sofa")
    x, y = sofa.footprint.centre
    with pytest.raises(ConfigError, match="inside a sofa"):
        SimRobot(engine, Pose(x, y, 0), 16, lambda im: im)
    with pytest.raises(ConfigError, match="outside the house"):
        SimRobot(engine, Pose(-5, -5, 0), 16, lambda im: im)
    engine.close()


def test_privacy_mode_delivers_only_the_ulr_frame():
    world = build_world(CFG.world, 0, 0)
    engine = make_engine(CFG, world)
    seen = []
    robot = SimRobot(engine, Pose(*world.corridor.centre, 0), 64, lambda im: (seen.append(im.shape), im[::4, ::4])[1])
    frame = robot.capture()
    assert frame.hr is None and frame.lr.shape == (16, 16, 3) and seen == [(64, 64, 3)]
    assert robot.truth().shape == (64, 64)
    engine.close()
