"""The world on the engine: labels agree with the engine's own geometry, every geom has a class, seeds fix it."""

from __future__ import annotations

import numpy as np
import pytest

from ulrzoo.data.classes import CLASS_INDEX, NUM_CLASSES
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.engine import Pose, make_engine
from ulrzoo.nav.mujoco_engine import MujocoEngine, world_mjcf
from ulrzoo.nav.simworld import random_pose
from ulrzoo.nav.world import TARGET_CLASSES, build_world

CFG = load_nav_config()


@pytest.fixture(scope="module")
def scene():
    world = build_world(CFG.world, plan_seed=0, layout_seed=0)
    s = make_engine(CFG, world)
    assert isinstance(s, MujocoEngine)   # the configured default
    yield s
    s.close()


def test_the_four_targets_and_the_structure_are_always_there():
    for layout in range(6):
        world = build_world(CFG.world, plan_seed=layout, layout_seed=layout)
        assert set(TARGET_CLASSES) <= world.classes_present()
        assert {"wall", "ceiling", "window"} <= world.classes_present()
        assert 2 <= len(world.rooms) == len(world.doors) <= 4


def test_every_engine_geom_has_one_of_the_paper_classes(scene):
    classes = scene.geom_class
    assert len(classes) == scene.model.ngeom
    assert classes.min() >= 0 and classes.max() < NUM_CLASSES
    assert classes[0] == CLASS_INDEX["floor"]   # the plane


def test_rendered_labels_agree_with_the_engines_ray_caster(scene):
    """mj_ray intersects the model's geometry without rendering: the class of the geom it hits through a
    pixel's centre must be that pixel's label."""
    size = 32
    rng = np.random.default_rng(0)
    checked = agree = 0
    for _ in range(4):   # robot poses (never inside furniture: a camera inside a box sees through its faces)
        x, y, yaw = random_pose(scene.world, rng, radius=0.2)
        _, labels = scene.render(Pose(x, y, yaw), size)
        for _ in range(40):
            r, c = rng.integers(0, size, 2)
            u, v = (c + 0.5) / size * 2 - 1, 1 - (r + 0.5) / size * 2
            geom = scene.ray_geom(Pose(x, y, yaw), u, v)
            expected = 0 if geom < 0 else scene.geom_class[geom]
            checked += 1
            agree += int(labels[r, c] == expected)
    # pixels on an edge between two geoms may differ by rasterisation; nearly all must agree
    assert agree / checked >= 0.95, f"{agree}/{checked} pixels agree with mj_ray"


def test_the_same_seeds_give_the_same_world_and_other_layouts_move_the_furniture():
    a = build_world(CFG.world, 3, 1)
    b = build_world(CFG.world, 3, 1)
    c = build_world(CFG.world, 3, 2)
    assert world_mjcf(a) == world_mjcf(b) and a.textures() == b.textures()
    assert [r for r in a.rooms] == [r for r in c.rooms]          # the same house ...
    assert [p.footprint for p in a.pieces] != [p.footprint for p in c.pieces]   # ... furnished differently


def test_a_process_that_rendered_can_still_import_torchs_compiler():
    # Mesa's llvmpipe (EGL on a CPU) loads the system libLLVM at the first render; importing triton after that
    # segfaulted the process (`ulrzoo nav` then anything that imports torch._dynamo: torchvision.ops, export).
    # A fresh interpreter, so that nothing here has imported triton already.
    import subprocess
    import sys

    program = ("from ulrzoo.nav.config import load_nav_config\n"
               "from ulrzoo.nav.engine import Pose\n"
               "from ulrzoo.nav.mujoco_engine import MujocoEngine\n"
               "from ulrzoo.nav.world import build_world\n"
               "world = build_world(load_nav_config().world, plan_seed=0, layout_seed=0)\n"
               "x, y = world.corridor.centre\n"
               "MujocoEngine(world).render(Pose(x, y, 0.0), 32)\n"
               "import torch._dynamo\n"
               "print('compiler imported after a render')\n")
    proc = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "compiler imported after a render" in proc.stdout, proc.stderr[-2000:]
