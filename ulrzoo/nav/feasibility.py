"""Every trial can be won: each target instance of a house has a pose from which the success rule holds.

The world builder (:mod:`ulrzoo.nav.world`) knows no engine; this module checks its houses with one. For each
instance of a target class it looks for success viewpoints (:func:`ulrzoo.nav.scoring.success_viewpoints`: free
points from which the camera, facing the instance, sees the class cover the stop fraction, rendered with the
engine's labels: the success rule itself). A painting without one is hung lower, 10 cm at a time (a 0.8 m camera
pitched down 15 degrees cannot see one at 1.1-1.3 m fill 40% of its frame); any other instance without one, or
a painting that no height helps, makes the layout be drawn again (layout seed + 1000 k). Houses are checked once
per process (a cache keyed by the settings and the seeds).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass

from omegaconf import OmegaConf

from ulrzoo.nav.engine import make_engine
from ulrzoo.nav.scoring import success_viewpoints
from ulrzoo.nav.world import TARGET_CLASSES, World, build_world, lower_piece

log = logging.getLogger(__name__)

Point = tuple[float, float]
REDRAWS = 10          # layouts drawn before giving up
LOWEST_PAINTING = 0.55   # m: a painting's centre is never hung lower than this


@dataclass
class FeasibleWorld:
    world: World
    viewpoints: dict[str, list[Point]]    # target class -> success viewpoints of all its instances
    moved: list[str]                      # what was changed to make it feasible, in words
    layout_seed: int                      # the layout actually used


_CACHE: dict[str, FeasibleWorld] = {}


def _key(cfg, plan_seed: int, layout_seed: int) -> str:
    node = {k: OmegaConf.to_container(cfg[k], resolve=True) for k in ("world", "engine", "robot")}
    return json.dumps([node, float(cfg.algorithm.stop_fraction), int(plan_seed), int(layout_seed)], sort_keys=True)


def instance_viewpoints(engine, index: int, radius: float, stop_fraction: float) -> list[Point]:
    piece = engine.world.pieces[index]
    return success_viewpoints(engine, piece.cls, radius, stop_fraction, piece=index)


def feasible_world(cfg, plan_seed: int, layout_seed: int = 0, targets: tuple[str, ...] = TARGET_CLASSES) -> FeasibleWorld:
    """The house ``plan_seed`` furnished by ``layout_seed``, with every instance of ``targets`` reachable by the
    success rule (see the module docstring). RuntimeError when no layout of REDRAWS can be made feasible."""
    key = _key(cfg, plan_seed, layout_seed)
    if key in _CACHE:
        return _CACHE[key]
    radius, stop = float(cfg.robot.radius), float(cfg.algorithm.stop_fraction)
    moved: list[str] = []
    for redraw in range(REDRAWS):
        seed = int(layout_seed) + 1000 * redraw
        world = build_world(cfg.world, plan_seed=int(plan_seed), layout_seed=seed)
        engine = make_engine(cfg, world)
        try:
            views: dict[str, list[Point]] = {t: [] for t in targets}
            ok = True
            for i, piece in enumerate(world.pieces):
                if piece.cls not in targets:
                    continue
                found = instance_viewpoints(engine, i, radius, stop)
                while not found and piece.cls == "painting" and lower_piece(world, i, 0.1, LOWEST_PAINTING):
                    engine.close()
                    engine = make_engine(cfg, world)   # the engine holds the geometry it was built with
                    found = instance_viewpoints(engine, i, radius, stop)
                    if found:
                        moved.append(f"painting {i} hung lower, at {world_piece_height(world, i):.2f} m")
                if not found:
                    moved.append(f"layout {seed}: {piece.cls} {i} has no success viewpoint; layout drawn again")
                    ok = False
                    break
                views[piece.cls].extend(found)
            if ok:
                fw = FeasibleWorld(world, views, moved, seed)
                _CACHE[key] = fw
                for m in moved:
                    log.info("nav: house %d: %s", plan_seed, m)
                return fw
        finally:
            engine.close()
    raise RuntimeError(f"nav: no layout of house {plan_seed} (layout seeds {layout_seed} + 1000 k, k < {REDRAWS}) "
                       f"lets every instance of {list(targets)} be seen at the stop fraction {stop}; {moved[-3:]}")


def world_piece_height(world: World, index: int) -> float:
    """The centre height of piece ``index`` (its highest box's centre: a painting is one box)."""
    return max(b.centre[2] for b in world.boxes if b.piece == index)
