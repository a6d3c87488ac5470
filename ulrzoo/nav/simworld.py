"""``data=simworld``: training data from the navigation worlds, in the cache format ``prepare`` writes.

Frames are rendered from random collision-free robot poses in random houses (:mod:`ulrzoo.nav.world`),
with the robot's own camera (height, pitch, field of view of conf/nav), labels from the engine's
segmentation and depth in millimetres. Four in ten poses face a random piece of furniture from 0.5-2.5 m
(the views an approach goes through); the rest look anywhere. Everything is a pure function of ``seed``
and the split sizes: the cache folder is named by them and rendered once (atomically, through
``ulrzoo.data.cache.CacheWriter``), then read as any prepared cache.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.cache import CacheWriter, read_manifest
from ulrzoo.data.classes import NUM_CLASSES
from ulrzoo.data.datamodule import ULRDataModule
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.prepared import prepared_datamodule
from ulrzoo.nav.config import load_nav_config, locate
from ulrzoo.nav.engine import Engine, Pose, engine_target, make_engine
from ulrzoo.nav.world import World, build_world, circle_hits

log = logging.getLogger(__name__)

FRAMES_PER_WORLD = 20
_SPLIT_WORD = {"train": 0, "val": 1, "test": 2}


def nav_config():
    """The navigation settings (conf/nav/default.yaml): the world, robot and engine the frames are rendered with."""
    return load_nav_config()


def random_pose(world: World, rng: np.random.Generator, radius: float) -> tuple[float, float, float]:
    """A collision-free pose: 40% facing a random piece from 0.5-2.5 m, else anywhere, any heading."""
    obstacles = world.obstacles()
    regions = [world.corridor, *world.rooms]
    areas = np.array([(r.x1 - r.x0) * (r.y1 - r.y0) for r in regions])
    for _ in range(200):
        if world.pieces and rng.random() < 0.4:
            piece = world.pieces[int(rng.integers(len(world.pieces)))]
            cx, cy = piece.footprint.centre
            d, a = rng.uniform(0.5, 2.5), rng.uniform(0, 2 * math.pi)
            x, y = cx + d * math.cos(a), cy + d * math.sin(a)
            yaw = math.degrees(math.atan2(cy - y, cx - x)) + rng.normal(0, 8)
        else:
            r = regions[int(rng.choice(len(regions), p=areas / areas.sum()))]
            x, y = rng.uniform(r.x0, r.x1), rng.uniform(r.y0, r.y1)
            yaw = rng.uniform(0, 360)
        if world.region_of(x, y) is not None and not any(circle_hits(x, y, radius, o) for o in obstacles):
            return x, y, yaw % 360
    raise RuntimeError(f"random_pose: no free pose found in plan {world.plan_seed} / layout {world.layout_seed}")


def render_split(writer: CacheWriter, split: str, n: int, size: int, seed: int, cfg) -> None:
    """``n`` frames of ``split`` at ``size``, 20 per world, on the engine of ``cfg`` (the navigation settings)."""
    out = writer.create_split(split, n, size, with_depth=True)
    engine: Engine | None = None
    for i in range(n):
        w = i // FRAMES_PER_WORLD
        if i % FRAMES_PER_WORLD == 0:
            if engine is not None:
                engine.close()
            world_seed = [int(seed), _SPLIT_WORD[split], w]
            plan = int(np.random.SeedSequence(world_seed).generate_state(1)[0])
            world = build_world(cfg.world, plan_seed=plan, layout_seed=w)
            engine = make_engine(cfg, world)
            rng = np.random.default_rng([*world_seed, 9])
        pose = Pose(*random_pose(engine.world, rng, float(cfg.robot.radius)))
        rgb, labels = engine.render(pose, size)
        out.rgb[i], out.label[i] = rgb, labels
        out.depth[i] = engine.depth_mm(pose, size)
        out.names[i] = f"{split}-w{w:04d}-{i:05d}"
    if engine is not None:
        engine.close()


def cache_folder(root: str | Path, seed: int, size: int, splits: dict[str, int]) -> Path:
    counts = "-".join(f"{k}{int(splits[k])}" for k in ("train", "val", "test") if k in splits)
    return Path(root) / f"seed{int(seed)}-{int(size)}px-{counts}"


def ensure_simworld(root: str | Path, seed: int, size: int, splits: dict[str, int]) -> Path:
    """The cache of (seed, size, splits) under ``root``, rendered now if it is not there yet."""
    for name, n in splits.items():
        if name not in _SPLIT_WORD or n is None or int(n) != n or int(n) < 1:
            raise ConfigError(f"data=simworld: data.splits.{name}={n!r}; give positive counts for train, val, test "
                              "(a rendered set has no 'all')")
    folder = cache_folder(root, seed, size, splits)
    cfg = nav_config()
    renderer = str(getattr(locate(engine_target(cfg)), "name", engine_target(cfg)))   # "mujoco"
    if (folder / "manifest.json").is_file():
        made_by = read_manifest(folder).get("renderer", "mujoco")
        if made_by != renderer:   # frames of another engine are other data: never reuse them silently
            raise ConfigError(f"data=simworld: {folder} was rendered by the {made_by} engine, the nav config's engine "
                              f"is {renderer}; delete that folder (or set data.root elsewhere) to render it again")
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    log.info("simworld: rendering %s frames at %d px into %s (once; later runs reuse it)",
             " + ".join(f"{int(n)} {k}" for k, n in splits.items()), int(size), folder)
    with CacheWriter(folder) as writer:
        for name, n in splits.items():
            render_split(writer, name, int(n), int(size), int(seed), cfg)
        writer.commit({"source": "simworld", "seed": int(seed), "renderer": renderer,
                       "frames_per_world": FRAMES_PER_WORLD, "split": {k: int(v) for k, v in splits.items()}})
    return folder


def simworld_datamodule(root: str | Path, world_seed: int, hr_size: int, degradation: Degradation,
                        splits: dict[str, int], batch_size: int = 8, num_workers: int = 0,
                        eval_batch_size: int | None = None, num_classes: int = NUM_CLASSES, seed: int = 0,
                        depth: bool = False, name: str | None = "simworld", pin_memory: bool = False) -> ULRDataModule:
    """Render (once) and load the simworld set of ``world_seed`` at ``hr_size``."""
    splits = {k: int(v) for k, v in dict(splits).items()}
    folder = ensure_simworld(root, world_seed, hr_size, splits)
    return prepared_datamodule(folder, hr_size=hr_size, degradation=degradation, batch_size=batch_size,
                               num_workers=num_workers, eval_batch_size=eval_batch_size, num_classes=num_classes,
                               seed=seed, depth=depth, name=name, splits=splits, pin_memory=pin_memory)
