"""Episode scores: success on the ground truth, SPL (Anderson et al. 2018) and temporal consistency.

SPL = S * l / max(p, l), with l the shortest collision-free path from the start to a success viewpoint
(geodesic on a 5 cm occupancy grid of the world, the robot's radius inflated) and p the path the robot took.
Success viewpoints are the free points (10 cm grid) from which the camera, facing an instance of the target,
sees it cover the stop fraction: rendered with the engine's labels, i.e. the success rule itself (a view
turned off the instance's centre could do better, so l can be slightly long).

Temporal consistency: over consecutive frames, the share of the pixels whose true class did not change
where the predicted class did not change either (1.0 for the oracle, lower for a flickering segmenter).
"""

from __future__ import annotations

import numpy as np
from skimage.graph import MCP_Geometric

from ulrzoo.data.classes import CLASS_INDEX
from ulrzoo.nav.engine import Engine, Pose
from ulrzoo.nav.world import World, circle_hits

GRID = 0.05   # occupancy cell (m)


def occupancy(world: World, radius: float) -> tuple[np.ndarray, tuple[float, float]]:
    """Free-space grid (True = the robot's centre may be there) and its origin (x0, y0)."""
    b = world.bounds
    nx, ny = int(np.ceil((b.x1 - b.x0) / GRID)) + 1, int(np.ceil((b.y1 - b.y0) / GRID)) + 1
    xs = b.x0 + np.arange(nx) * GRID
    ys = b.y0 + np.arange(ny) * GRID
    free = np.zeros((ny, nx), dtype=bool)
    for r in world.free_regions:
        free[(ys[:, None] >= r.y0) & (ys[:, None] <= r.y1) & (xs[None] >= r.x0) & (xs[None] <= r.x1)] = True
    for fp in world.obstacles():
        g = fp.grown(radius)
        ix = np.nonzero((xs >= g.x0) & (xs <= g.x1))[0]
        iy = np.nonzero((ys >= g.y0) & (ys <= g.y1))[0]
        for j in iy:
            for i in ix:
                if free[j, i] and circle_hits(xs[i], ys[j], radius, fp):
                    free[j, i] = False
    return free, (b.x0, b.y0)


def success_viewpoints(engine: Engine, target: str, radius: float, stop_fraction: float, size: int = 32,
                       step: float = 0.1, max_distance: float = 1.6, piece: int | None = None) -> list[tuple[float, float]]:
    """Free points from which the camera, facing an instance of ``target``, sees it cover ``stop_fraction``
    of the frame: rendered with the engine's labels (the success rule itself), on a ``step`` grid around
    every instance (only the instance ``world.pieces[piece]`` when given)."""
    world = engine.world
    obstacles = world.obstacles()
    out = []
    cls_id = int(CLASS_INDEX[target])
    for k, instance in enumerate(world.pieces):
        if instance.cls != target or (piece is not None and k != piece):
            continue
        cx, cy = instance.footprint.centre
        for x in np.arange(cx - max_distance, cx + max_distance + 1e-9, step):
            for y in np.arange(cy - max_distance, cy + max_distance + 1e-9, step):
                if world.region_of(x, y) is None or any(circle_hits(x, y, radius, o) for o in obstacles):
                    continue
                yaw = float(np.degrees(np.arctan2(cy - y, cx - x)))
                _, labels = engine.render(Pose(float(x), float(y), yaw), size, rgb=False)
                if (labels == cls_id).mean() >= stop_fraction:
                    out.append((float(x), float(y)))
    return out


def shortest_path(world: World, start: tuple[float, float], goals: list[tuple[float, float]],
                  radius: float) -> float | None:
    """Geodesic length (m) of the shortest collision-free path from ``start`` to the nearest of ``goals``
    (8-connected grid, the robot's radius inflated); None when none is reachable."""
    if not goals:
        return None
    free, (x0, y0) = occupancy(world, radius)
    ny, nx = free.shape

    def cell(p):
        return min(max(int(round((p[1] - y0) / GRID)), 0), ny - 1), min(max(int(round((p[0] - x0) / GRID)), 0), nx - 1)

    si, sj = cell(start)
    costs = np.where(free, 1.0, np.inf)
    costs[si, sj] = 1.0   # the start cell itself (it may touch an inflated corner)
    goal = np.zeros_like(free)
    for g in goals:
        if not (0 <= (g[1] - y0) / GRID <= ny - 1 and 0 <= (g[0] - x0) / GRID <= nx - 1):
            continue   # outside the house
        gi, gj = cell(g)
        costs[gi, gj] = 1.0
        goal[gi, gj] = True
    cum, _ = MCP_Geometric(costs, fully_connected=True).find_costs([(si, sj)])
    best = float(np.min(np.where(goal, cum, np.inf)))
    return None if not np.isfinite(best) else best * GRID


def spl(success: bool, shortest: float | None, taken: float) -> float:
    """One episode's term of SPL: S * l / max(p, l) (0 without success or without a shortest path)."""
    if not success or shortest is None:
        return 0.0
    return float(shortest / max(taken, shortest)) if max(taken, shortest) > 0 else 1.0


def soft_spl(shortest: float | None, final: float | None, taken: float) -> float:
    """One episode's term of SoftSPL (Datta et al. 2021): (1 - d_T / d_0) * l / max(p, l), with d_0 = l the
    shortest path from the start and d_T the geodesic distance left at the end (both to the nearest success
    viewpoint): partial credit for getting closer. 0 when no viewpoint is reachable; clipped at 0."""
    if shortest is None or final is None:
        return 0.0
    if shortest <= 0:
        return 1.0 if final <= 0 else 0.0
    progress = max(0.0, 1.0 - final / shortest)
    return float(progress * shortest / max(taken, shortest))


def distance_to_instances(world: World, point: tuple[float, float], target: str, radius: float) -> float | None:
    """Geodesic distance (m) from the robot's centre at ``point`` to the surface of the nearest instance of
    ``target``: the shortest path to a free point touching the instance's footprint (``radius`` + 5 cm from it,
    sampled every 5 cm round it), plus that gap. Habitat's ObjectNav counts a stop within 1 m of an instance
    as a success. None without a reachable instance."""
    goals = []
    for p in world.pieces:
        if p.cls != target:
            continue
        g = p.footprint.grown(radius + 0.05)
        xs = np.arange(g.x0, g.x1 + 1e-9, GRID)
        ys = np.arange(g.y0, g.y1 + 1e-9, GRID)
        goals += [(float(x), g.y0) for x in xs] + [(float(x), g.y1) for x in xs]
        goals += [(g.x0, float(y)) for y in ys] + [(g.x1, float(y)) for y in ys]
    obstacles = world.obstacles()
    goals = [q for q in goals if world.region_of(*q) is not None and not any(circle_hits(*q, radius, o) for o in obstacles)]
    d = shortest_path(world, point, goals, radius)
    return None if d is None else d + radius + 0.05


def temporal_consistency(preds: list[np.ndarray], truths: list[np.ndarray]) -> float | None:
    """Share of (pixel, consecutive frame pair) with an unchanged true class whose prediction is unchanged."""
    kept = stable = 0
    for p0, p1, t0, t1 in zip(preds, preds[1:], truths, truths[1:]):
        same_truth = t0 == t1
        kept += int(same_truth.sum())
        stable += int((same_truth & (p0 == p1)).sum())
    return None if kept == 0 else stable / kept
