"""What the robot has seen of the house, and where it has not looked yet: the exploration memory (ours).

The paper's FloorBasedNavigation follows the floor centreline and says "not found" when there is no valid
waypoint; it leaves open how the robot remembers where it has been. Ours is frontier-based exploration
(Yamauchi 1997) on the segmented floor, in the robot's own (odometry) coordinates:

- every segmented frame is projected onto the floor plane with the camera's geometry (within ``range_m``): its
  floor pixels mark cells *free*, the floor pixel under a non-floor one marks the cell where the floor ends
  *blocked* (a wall, a piece of furniture); the disc the robot stood on (under its camera's view) is free;
- an **opening** is a connected run of free cells that border cells never seen, where the floor was seen to
  run on past ``range_m`` (a room seen through its door, the corridor going on) or behind furniture, of at least
  ``min_opening_m``; once none is left, any run of free cells bordering the unseen is one (a second round);
  openings near a branch of the paper's 35 px rule (a door in the floor boundary) come first
  (``branch_bonus_m``);
- the robot goes to the opening nearest along the free cells (a route it can plan: every cell of it was seen
  as floor), and an opening is *entered* when looking around there has seen what lay beyond it. One that two
  tries (``max_attempts``) could not reach is given up. "Not found" means that no opening is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from ulrzoo.nav.engine import Camera, Pose

Point = tuple[float, float]
UNKNOWN, FREE, BLOCKED = 0, 1, 2


def simplify(path: list[Point], tolerance: float) -> list[Point]:
    """Ramer-Douglas-Peucker: the fewest points of ``path`` whose polyline stays within ``tolerance`` of it
    (fewer turns, so fewer steps, on a planned route). Written here: skimage's approximate_polygon treats its
    input as a polygon contour; a dozen lines of ours keep the ends of an open path."""
    if len(path) < 3:
        return list(path)
    a, b = np.asarray(path[0]), np.asarray(path[-1])
    pts = np.asarray(path[1:-1])
    ab = b - a
    norm = float(np.hypot(*ab))
    if norm < 1e-9:
        dist = np.hypot(*(pts - a).T)
    else:
        dist = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / norm
    i = int(np.argmax(dist))
    if dist[i] <= tolerance:
        return [path[0], path[-1]]
    left = simplify(path[:i + 2], tolerance)
    return left[:-1] + simplify(path[i + 1:], tolerance)


def floor_offsets(camera: Camera, size: int, row_shift: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each pixel of a ``size`` frame: the floor point it sees, as (forward, left) metres from the robot,
    and whether it looks below the horizon (the camera's pinhole geometry, as Camera.pixel_rays at yaw 0).
    ``row_shift``: through a point that many rows below each pixel's centre (-0.5: its upper edge)."""
    right, up, fwd = camera.axes(Pose(0.0, 0.0, 0.0))
    t = math.tan(math.radians(camera.fovy_deg) / 2)
    c = (np.arange(size) + 0.5) / size * 2 - 1
    u, v = c[None, :], -(c[:, None] + 2 * row_shift / size)
    d = fwd + (u * t)[..., None] * right + (v * t)[..., None] * up
    below = d[..., 2] < -1e-6
    s = np.where(below, -camera.height / np.where(below, d[..., 2], -1.0), 0.0)
    return s * d[..., 0], s * d[..., 1], below


@dataclass
class Opening:
    x: float
    y: float
    cells: int              # its size (free cells bordering the unseen)
    branch: bool            # a branch of the paper's rule lies near it


class ExplorationMap:
    """An occupancy grid of what the frames showed (see the module docstring).

    Args:
        camera: the robot's camera (its geometry projects the frames).
        size: the side of the segmented frames.
        cell_m: grid cell side; range_m: floor farther than this is not projected (a 64 px row there spans a metre).
        radius: the robot's radius (routes keep it off blocked cells).
        min_opening_m: a frontier shorter than this is no opening.
        max_attempts: tries to reach an opening before it is given up.
    """

    def __init__(self, camera: Camera, size: int, cell_m: float = 0.1, range_m: float = 3.5, radius: float = 0.2,
                 min_opening_m: float = 0.4, max_attempts: int = 2, extent_m: float = 40.0) -> None:
        self.cell, self.range_m, self.radius = float(cell_m), float(range_m), float(radius)
        self.min_cells = max(1, int(round(min_opening_m / cell_m)))
        self.max_attempts = int(max_attempts)
        n = int(round(2 * extent_m / cell_m))
        self.origin = -extent_m
        self.free = np.zeros((n, n), np.int32)      # times seen as floor
        self.blocked = np.zeros((n, n), np.int32)   # times seen as where the floor ends
        self.open = np.zeros((n, n), bool)          # seen as floor that runs on past range_m
        self.stood = np.zeros((n, n), bool)         # cells the robot's centre has been on
        self.under = np.zeros((n, n), bool)         # the discs under the camera's view round them
        self.size = int(size)
        self._fwd, self._left, self._below = floor_offsets(camera, self.size)
        self._edge_fwd, self._edge_left, _ = floor_offsets(camera, self.size, -0.5)   # where a pixel's top edge meets the floor
        self._dist = np.where(self._below, np.hypot(self._fwd, self._left), np.inf)
        # the floor right round the robot is below the camera's view: a disc the robot has been over (it sees
        # no nearer than this): known floor unless seen blocked. Only its centre cell is passable as such:
        # a disc may reach past a thin wall, and routes must not
        nearest = float(np.hypot(self._fwd, self._left)[self._below].min())
        self.blind_m = min(nearest, self.radius + 0.25)
        k = int(math.ceil(self.blind_m / self.cell))
        di, dj = np.mgrid[-k:k + 1, -k:k + 1]
        self._disc = [(int(a), int(b)) for a, b in zip(di.ravel(), dj.ravel()) if math.hypot(a, b) * self.cell <= self.blind_m]
        self.branches: list[Point] = []
        self.failed: list[Point] = []

    # --- cells ---------------------------------------------------------------------------------------------
    def cell_of(self, x, y):
        """(row, col) indices of world points (arrays or scalars); row = y, col = x."""
        return (np.floor((np.asarray(y) - self.origin) / self.cell).astype(int),
                np.floor((np.asarray(x) - self.origin) / self.cell).astype(int))

    def cell_at(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of one world point."""
        i, j = self.cell_of(x, y)
        return int(i), int(j)

    def centre_of(self, i: int, j: int) -> Point:
        return (self.origin + (j + 0.5) * self.cell, self.origin + (i + 0.5) * self.cell)

    def state(self) -> np.ndarray:
        """UNKNOWN / FREE / BLOCKED per cell."""
        s = np.full(self.free.shape, UNKNOWN, np.uint8)
        # far rows of a low-resolution frame land more than a cell apart: close the gaps between them
        seen = ndimage.binary_closing(self.free > 0, structure=np.ones((3, 3)), iterations=2)
        s[seen | self.under] = FREE
        # an edge is seen once per view where floor pixels fill the cell several times: it weighs three
        s[(self.blocked > 0) & (3 * self.blocked >= self.free)] = BLOCKED
        s[self.stood] = FREE
        return s

    # --- observing -----------------------------------------------------------------------------------------
    def walk(self, x: float, y: float) -> None:
        """The robot stands at (x, y): the disc under its camera's view there is known floor."""
        i, j = self.cell_at(x, y)
        self.stood[i, j] = True
        for a, b in self._disc:
            self.under[i + a, j + b] = True

    def observe(self, pose: Pose, floor: np.ndarray, furniture: np.ndarray | None = None) -> None:
        """Project one frame's floor mask (True = floor) taken at ``pose`` onto the grid; ``furniture`` (True where
        the frame shows a piece of furniture) tells where the floor ends at something it runs on behind."""
        floor = np.asarray(floor, bool)
        yaw = math.radians(pose.yaw)
        c, s = math.cos(yaw), math.sin(yaw)

        def world(fwd, left, mask):
            return self.cell_of(pose.x + c * fwd[mask] - s * left[mask], pose.y + s * fwd[mask] + c * left[mask])

        near = self._dist <= self.range_m
        seen = floor & near
        np.add.at(self.free, world(self._fwd, self._left, seen), 1)
        # where the floor ends: the top edge of a floor pixel under a non-floor one (a wall's or a piece's base)
        above = np.zeros_like(floor)
        above[1:] = ~floor[:-1] & self._below[:-1]
        edge = seen & above
        np.add.at(self.blocked, world(self._edge_fwd, self._edge_left, edge), 1)
        # where the floor runs on: the last mapped pixel of a column's floor run that goes on a metre past
        # range_m (the topmost pixel of the run, found row by row), or that ends under furniture (the floor
        # behind it is hidden, not gone)
        top = np.tile(np.arange(floor.shape[0])[:, None], (1, floor.shape[1]))
        for r in range(1, floor.shape[0]):
            cont = floor[r] & floor[r - 1]
            top[r, cont] = top[r - 1, cont]
        far = np.take_along_axis(self._dist, top, axis=0)
        last = np.zeros_like(floor)
        last[1:] = seen[1:] & ~near[:-1] & floor[:-1]
        runs_on = last & (far >= self.range_m + 1.0)
        if furniture is not None:
            runs_on[1:] |= edge[1:] & np.asarray(furniture, bool)[:-1]
        self.open[world(self._fwd, self._left, runs_on)] = True

    def bumped(self, pose: Pose) -> None:
        """A bump at ``pose``: the cells just ahead of the robot's edge are blocked."""
        yaw = math.radians(pose.yaw)
        for side in (-0.1, 0.0, 0.1):
            x = pose.x + math.cos(yaw) * (self.radius + self.cell) - math.sin(yaw) * side
            y = pose.y + math.sin(yaw) * (self.radius + self.cell) + math.cos(yaw) * side
            i, j = self.cell_of(x, y)
            self.blocked[i, j] += 1000   # felt, not seen: it outweighs any view of floor there

    def add_branch(self, x: float, y: float) -> None:
        self.branches.append((float(x), float(y)))

    def tried(self, opening: Opening) -> None:
        """The robot went for ``opening``: if a frontier is still there after ``max_attempts`` visits (it could
        not be reached, or what lies beyond it cannot be seen), it is given up."""
        self.failed.append((opening.x, opening.y))

    # --- openings and routes -------------------------------------------------------------------------------
    @property
    def _radius_cells(self) -> int:
        return max(1, int(math.ceil(self.radius / self.cell)))

    def _passable(self, state: np.ndarray, radius_cells: int | None = None) -> np.ndarray:
        """Cells the robot's centre may cross: free, and farther than its radius (``radius_cells``) from anything
        blocked; the cells it stood on."""
        r = self._radius_cells if radius_cells is None else radius_cells
        blocked = ndimage.binary_dilation(state == BLOCKED, iterations=r) if r > 0 else state == BLOCKED
        return ((state == FREE) & ~blocked) | self.stood

    def openings(self, strict: bool = True) -> list[Opening]:
        """The frontiers: connected runs of passable cells that touch a never-seen cell, at least
        ``min_opening_m`` long, except those given up. ``strict``: only where the floor was seen to run on (past
        the range, or behind furniture); otherwise any (the second round, once the strict ones are done: an edge
        of the map seen only at a slant)."""
        state = self.state()
        unknown = state == UNKNOWN
        frontier = self._passable(state) & ndimage.binary_dilation(unknown) & ~unknown
        if strict:   # within half a metre of it: a cell by furniture is blocked, and routes keep off by a radius
            frontier &= ndimage.binary_dilation(self.open, iterations=5)
        labels, n = ndimage.label(frontier, structure=np.ones((3, 3)))
        clearance = ndimage.distance_transform_edt(state != BLOCKED)   # in cells
        out = []
        for k in range(1, n + 1):
            ii, jj = np.nonzero(labels == k)
            if ii.size < self.min_cells:
                continue
            # its cell farthest from anything blocked (the middle of a door), then nearest its middle
            m = int(np.lexsort(((ii - ii.mean()) ** 2 + (jj - jj.mean()) ** 2, -clearance[ii, jj]))[0])
            x, y = self.centre_of(int(ii[m]), int(jj[m]))
            if sum(math.dist((x, y), f) < 1.0 for f in self.failed) >= self.max_attempts:
                continue
            branch = any(math.dist((x, y), b) < 1.0 for b in self.branches)
            out.append(Opening(x, y, int(ii.size), branch))
        return out

    def _search(self, here: Point, radius_cells: int) -> tuple[MCP_Geometric, np.ndarray]:
        """Route costs from ``here`` over the map (the MCP and its cumulative costs, in cells): 1 a step on
        passable cells, more near anything not seen as floor (a route keeps to the middle of a door and off walls
        seen only edge-on), none elsewhere."""
        state = self.state()
        clearance = ndimage.distance_transform_edt(state == FREE) * self.cell
        costs = np.where(self._passable(state, radius_cells), 1.0 + 4.0 * np.clip((0.5 - clearance) / 0.5, 0.0, 1.0),
                         np.inf)
        start = self.cell_at(*here)
        costs[start] = 1.0
        mcp = MCP_Geometric(costs, fully_connected=True)
        cum, _ = mcp.find_costs([start])
        return mcp, cum

    def _route(self, mcp: MCP_Geometric, cell: tuple[int, int]) -> list[Point]:
        """The searched route to ``cell``, simplified to 10 cm, without its start."""
        return simplify([self.centre_of(i, j) for i, j in mcp.traceback(cell)], 0.1)[1:]

    def next_opening(self, here: Point, branch_bonus_m: float) -> tuple[Opening, list[Point]] | None:
        """The opening with the cheapest route (minus ``branch_bonus_m`` for a branch) and that route (points,
        simplified to 10 cm, without ``here``): among the strict openings first, then among any frontier; None
        when no opening is left. When none can be reached with the robot's radius kept off what is blocked,
        routes may shave it (a bump then tells more)."""
        for strict in (True, False):
            found = self._nearest(here, branch_bonus_m, self.openings(strict))
            if found is not None:
                return found
        return None

    def _nearest(self, here: Point, branch_bonus_m: float, ops: list[Opening]) -> tuple[Opening, list[Point]] | None:
        if not ops:
            return None
        for radius_cells in (self._radius_cells, self._radius_cells - 1):
            mcp, cum = self._search(here, radius_cells)
            best, best_cost = None, math.inf
            for o in ops:
                i, j = self.cell_at(o.x, o.y)
                c = float(cum[i, j]) * self.cell - (branch_bonus_m if o.branch else 0.0)
                if np.isfinite(cum[i, j]) and c < best_cost:
                    best, best_cost = o, c
            if best is not None:
                return best, self._route(mcp, self.cell_at(best.x, best.y))
        return None

    def route_to(self, here: Point, goal: Point, within_m: float = 1.0) -> list[Point] | None:
        """A route (simplified, without ``here``) to the reachable cell nearest ``goal`` and at most ``within_m``
        from it (the approach's way round what it bumped into); None when there is none."""
        mcp, cum = self._search(here, self._radius_cells)
        ii, jj = np.nonzero(np.isfinite(cum))
        if ii.size == 0:
            return None
        xs, ys = self.origin + (jj + 0.5) * self.cell, self.origin + (ii + 0.5) * self.cell
        d = np.hypot(xs - goal[0], ys - goal[1])
        k = int(np.argmin(d))
        cell = (int(ii[k]), int(jj[k]))
        if d[k] > within_m or cell == self.cell_at(*here):
            return None
        return self._route(mcp, cell)
