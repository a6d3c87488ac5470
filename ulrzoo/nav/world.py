"""Procedural indoor worlds: a corridor with doors into 2-4 rooms, furnished with the paper's classes.

A :class:`World` is plain data, with nothing of any engine in it: the boxes (centre, half sizes, a paper class,
a colour or a material, whether it blocks the robot), the materials (name -> texture, ``World.textures()``),
the rooms, the corridor, the doors, the placed pieces (the targets among them). The floor is the plane z = 0
under the whole house (class floor, material ``floor``); nothing hit is background. An engine
(:mod:`ulrzoo.nav.engine`; MuJoCo's in :mod:`ulrzoo.nav.mujoco_engine`) turns it into frames and labels.

The floor plan is a function of ``plan_seed``; the furniture layout of ``(plan_seed, layout_seed)``: the
protocol's repeats perturb the layout of one fixed house. Sofa, chair, table and painting are always present.
Furniture is built from boxes (no meshes); boxes are axis-aligned, pieces are turned in 90-degree steps to
face into their room.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.textures import MATERIALS, world_textures

TARGET_CLASSES = ("sofa", "chair", "table", "painting")
# classes placed besides the targets; "objects" and "books" ride on tables and shelves
EXTRA_CLASSES = ("bed", "furniture", "tv", "chair", "table", "objects", "sofa")
WALL_T = 0.1   # wall thickness (m)


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle on the floor (m)."""

    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 + margin <= x <= self.x1 - margin and self.y0 + margin <= y <= self.y1 - margin

    def grown(self, d: float) -> Rect:
        return Rect(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d)

    def overlaps(self, other: Rect) -> bool:
        return self.x0 < other.x1 and other.x0 < self.x1 and self.y0 < other.y1 and other.y0 < self.y1

    @property
    def centre(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2


def circle_hits(x: float, y: float, r: float, rect: Rect) -> bool:
    """Whether a circle of radius r at (x, y) overlaps an axis-aligned rectangle."""
    dx = max(rect.x0 - x, 0.0, x - rect.x1)
    dy = max(rect.y0 - y, 0.0, y - rect.y1)
    return dx * dx + dy * dy < r * r


@dataclass
class Box:
    """One box: centre and half sizes (m), its paper class, colour (RGBA in [0, 1]) or material, and whether it
    blocks the robot."""

    cls: str
    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    material: str | None = None
    solid: bool = True       # blocks the robot (walls, furniture); paintings and windows do not
    piece: int = -1          # the furniture piece it belongs to (-1: structure)

    @property
    def footprint(self) -> Rect:
        (x, y, _), (hx, hy, _) = self.centre, self.half
        return Rect(x - hx, y - hy, x + hx, y + hy)


@dataclass
class Piece:
    """One placed furniture piece (an instance of a class) and its floor footprint."""

    cls: str
    room: int                # index into World.rooms, -1 for the corridor
    footprint: Rect


@dataclass
class World:
    plan_seed: int
    layout_seed: int
    corridor: Rect
    rooms: list[Rect]
    doors: list[Rect]        # the door openings (in the corridor walls)
    boxes: list[Box] = field(default_factory=list)
    pieces: list[Piece] = field(default_factory=list)
    wall_height: float = 2.6
    room_side: list[int] = field(default_factory=list)   # +1: the room is at y > 0, -1: y < 0

    @property
    def free_regions(self) -> list[Rect]:
        return [self.corridor, *self.rooms, *self.doors]

    @property
    def bounds(self) -> Rect:
        rs = self.free_regions
        return Rect(min(r.x0 for r in rs), min(r.y0 for r in rs), max(r.x1 for r in rs), max(r.y1 for r in rs))

    def obstacles(self) -> list[Rect]:
        """Floor footprints of everything the robot cannot pass (walls and furniture)."""
        return [b.footprint for b in self.boxes if b.solid]

    def region_of(self, x: float, y: float) -> int | None:
        """-1 corridor, i room i, None outside (doors count as the corridor)."""
        if self.corridor.contains(x, y) or any(d.contains(x, y) for d in self.doors):
            return -1
        for i, r in enumerate(self.rooms):
            if r.contains(x, y):
                return i
        return None

    def classes_present(self) -> set[str]:
        return {b.cls for b in self.boxes}

    @property
    def materials(self) -> tuple[str, ...]:
        """The materials boxes may name (``Box.material``; the floor plane is ``floor``)."""
        return MATERIALS

    def textures(self) -> dict[str, bytes]:
        """Material name -> its texture (PNG bytes, a tileable pattern of this world's colours)."""
        return world_textures(self.plan_seed)


# ---------------------------------------------------------------------------------------------- plan
def _uniform(rng: np.random.Generator, lo_hi) -> float:
    lo, hi = (float(v) for v in lo_hi)
    return float(rng.uniform(lo, hi))


def _wall(x0: float, y0: float, x1: float, y1: float, h: float) -> Box:
    return Box("wall", ((x0 + x1) / 2, (y0 + y1) / 2, h / 2), ((x1 - x0) / 2, (y1 - y0) / 2, h / 2), material="wall")


def _check_world_config(cfg) -> None:
    lo, hi = (int(v) for v in cfg["rooms"])
    if not 1 <= lo <= hi:
        raise ConfigError(f"nav world.rooms must be [min, max] with 1 <= min <= max, got {list(cfg['rooms'])}; "
                          "fix it in conf/nav/default.yaml or with world.rooms=[2,4]")
    if float(cfg["door_width"]) < 0.7 or float(cfg["corridor_width"]) < 1.0:
        raise ConfigError("nav world: door_width must be >= 0.7 m and corridor_width >= 1.0 m so that the robot "
                          f"fits through (got {cfg['door_width']}, {cfg['corridor_width']})")


def build_plan(cfg, plan_seed: int) -> World:
    """The house of ``plan_seed``: corridor along +x, rooms on both sides, one door each; walls and ceiling."""
    _check_world_config(cfg)
    rng = np.random.default_rng([int(plan_seed), 1])
    n_rooms = int(rng.integers(int(cfg["rooms"][0]), int(cfg["rooms"][1]) + 1))
    cw, depth, h = float(cfg["corridor_width"]), _uniform(rng, cfg["room_depth"]), float(cfg["wall_height"])
    door_w = float(cfg["door_width"])
    sides = [1 if i % 2 == 0 else -1 for i in range(n_rooms)]
    rng.shuffle(sides)
    rooms: list[Rect] = []
    doors: list[Rect] = []
    room_side: list[int] = []
    x_end = {1: 0.0, -1: 0.0}
    for s in sides:
        w = _uniform(rng, cfg["room_width"])
        a = x_end[s]
        x_end[s] = a + w
        y_in, y_out = s * (cw / 2 + WALL_T / 2), s * (cw / 2 + depth)
        rooms.append(Rect(a + WALL_T / 2, min(y_in, y_out), a + w - WALL_T / 2, max(y_in, y_out)))
        dx = float(rng.uniform(a + 0.4 + door_w / 2, a + w - 0.4 - door_w / 2))
        ys = sorted([s * (cw / 2 - WALL_T / 2), s * (cw / 2 + WALL_T / 2)])
        doors.append(Rect(dx - door_w / 2, ys[0], dx + door_w / 2, ys[1]))
        room_side.append(s)
    length = max(x_end.values())
    corridor = Rect(WALL_T / 2, -cw / 2 + WALL_T / 2, length - WALL_T / 2, cw / 2 - WALL_T / 2)
    world = World(int(plan_seed), 0, corridor, rooms, doors, wall_height=h, room_side=room_side)
    boxes = world.boxes
    for s in (1, -1):   # the corridor wall of each side, cut at its doors
        y = s * cw / 2
        cuts = sorted((d.x0, d.x1) for d, ds in zip(doors, room_side) if ds == s)
        x = 0.0
        for d0, d1 in [*cuts, (length, length)]:
            if d0 > x:
                boxes.append(_wall(x, y - WALL_T / 2, d0, y + WALL_T / 2, h))
            x = d1
        if x_end[s] > 0:  # the outer wall of the side's rooms
            yo = s * (cw / 2 + depth)
            boxes.append(_wall(0.0, min(yo, yo + s * WALL_T), x_end[s], max(yo, yo + s * WALL_T), h))
    for r, s in zip(rooms, room_side):   # partitions: both x ends of every room
        y0, y1 = sorted([s * cw / 2, s * (cw / 2 + depth)])
        for x in (r.x0 - WALL_T / 2, r.x1 + WALL_T / 2):
            boxes.append(_wall(x - WALL_T / 2, y0, x + WALL_T / 2, y1, h))
    for x in (0.0, length):   # the corridor's end walls
        boxes.append(_wall(x - WALL_T / 2, -cw / 2, x + WALL_T / 2, cw / 2, h))
    b = world.bounds
    boxes.append(Box("ceiling", (b.centre[0], b.centre[1], h + 0.05), ((b.x1 - b.x0) / 2 + 0.2, (b.y1 - b.y0) / 2 + 0.2, 0.05),
                     material="ceiling", solid=False))
    return world


# ------------------------------------------------------------------------------------------ furniture
def _colour(rng: np.random.Generator, lo: float = 0.15, hi: float = 0.85) -> tuple[float, float, float, float]:
    return (*(float(v) for v in rng.uniform(lo, hi, size=3)), 1.0)


def _parts(cls: str, rng: np.random.Generator) -> tuple[list[tuple[str, tuple, tuple]], tuple[float, float]]:
    """Boxes of one piece in its own frame (front faces -y, origin at the footprint centre, z up):
    [(class, centre, half)], and the footprint half sizes."""
    if cls == "sofa":
        w, d = rng.uniform(0.8, 1.1), rng.uniform(0.4, 0.5)
        return [("sofa", (0, 0, 0.22), (w, d, 0.22)), ("sofa", (0, d - 0.1, 0.5), (w, 0.1, 0.3)),
                ("sofa", (-w + 0.1, 0, 0.35), (0.1, d, 0.13)), ("sofa", (w - 0.1, 0, 0.35), (0.1, d, 0.13))], (w, d)
    if cls == "chair":
        s = rng.uniform(0.22, 0.27)
        legs = [("chair", (sx * (s - 0.03), sy * (s - 0.03), 0.21), (0.03, 0.03, 0.21)) for sx in (-1, 1) for sy in (-1, 1)]
        return [("chair", (0, 0, 0.45), (s, s, 0.03)), ("chair", (0, s - 0.03, 0.72), (s, 0.03, 0.26)), *legs], (s, s)
    if cls == "table":
        w, d, top = rng.uniform(0.6, 0.85), rng.uniform(0.4, 0.55), rng.uniform(0.7, 0.78)
        legs = [("table", (sx * (w - 0.05), sy * (d - 0.05), top / 2), (0.05, 0.05, top / 2)) for sx in (-1, 1) for sy in (-1, 1)]
        # the top and its apron (the rails under it), as most dining and desk tables have
        parts = [("table", (0, 0, top), (w, d, 0.03)), ("table", (0, 0, top - 0.1), (w - 0.02, d - 0.02, 0.07)), *legs]
        if rng.random() < 0.6:   # something on it
            cls_on = "books" if rng.random() < 0.5 else "objects"
            parts.append((cls_on, (rng.uniform(-w / 2, w / 2), 0, top + 0.1), (0.12, 0.09, 0.07)))
        return parts, (w, d)
    if cls == "bed":
        w, d = rng.uniform(0.7, 0.9), rng.uniform(0.95, 1.05)
        return [("bed", (0, 0, 0.25), (w, d, 0.25)), ("bed", (0, d - 0.04, 0.55), (w, 0.04, 0.55))], (w, d)
    if cls == "furniture":   # a cabinet or bookshelf, books on its shelves
        w, d, hh = rng.uniform(0.4, 0.7), 0.2, rng.uniform(0.45, 1.0)
        parts = [("furniture", (0, 0, hh), (w, d, hh))]
        if hh > 0.7:
            parts.append(("books", (0, -d - 0.01, hh * 1.2), (w * 0.8, 0.02, 0.1)))
        return parts, (w, d)
    if cls == "tv":          # a tv on a low cabinet
        w = rng.uniform(0.45, 0.6)
        return [("furniture", (0, 0, 0.25), (w, 0.22, 0.25)), ("tv", (0, 0.05, 0.5 + 0.3), (w * 0.9, 0.03, 0.28))], (w, 0.22)
    if cls == "objects":     # a plant pot, a box
        s = rng.uniform(0.12, 0.2)
        return [("objects", (0, 0, s * 1.5), (s, s, s * 1.5))], (s, s)
    raise ValueError(f"no furniture builder for class {cls!r}")


def _turn(p: tuple, k: int) -> tuple:
    x, y, z = p
    for _ in range(k % 4):
        x, y = -y, x
    return (x, y, z)


def _turn_half(hf: tuple, k: int) -> tuple:
    return (hf[1], hf[0], hf[2]) if k % 2 else hf


def _wall_choices(room: Rect, door: Rect) -> list[tuple[str, int]]:
    """(wall, turns) for a room: the turns make the piece's back (+y) face the wall."""
    door_on_low = abs(door.y1 - room.y0) < 0.2 or abs(door.y0 - room.y0) < 0.2
    # the door's wall comes last: callers draw from the first three
    return [("y1", 0), ("x0", 1), ("x1", 3), ("y0", 2)] if door_on_low else [("y0", 2), ("x0", 1), ("x1", 3), ("y1", 0)]


def _place_piece(world: World, cls: str, room_i: int, rng: np.random.Generator, taken: list[Rect]) -> bool:
    room, door = world.rooms[room_i], world.doors[room_i]
    parts, (hx, hy) = _parts(cls, rng)
    # keep the doorway and a path into the room clear
    clear = Rect(door.x0 - 0.3, min(door.y0, door.y1) - 1.4, door.x1 + 0.3, max(door.y0, door.y1) + 1.4)
    walls = _wall_choices(room, door)
    for _ in range(60):
        if cls in ("table", "chair", "objects") and rng.random() < 0.5:
            k = int(rng.integers(0, 4))
            fx, fy = _turn_half((hx, hy, 0), k)[:2]
            x = rng.uniform(room.x0 + fx + 0.5, room.x1 - fx - 0.5)
            y = rng.uniform(room.y0 + fy + 0.5, room.y1 - fy - 0.5)
        else:
            wall, k = walls[int(rng.integers(0, 3))]   # never the door's wall
            fx, fy = _turn_half((hx, hy, 0), k)[:2]
            if wall in ("y0", "y1"):
                x = rng.uniform(room.x0 + fx + 0.05, room.x1 - fx - 0.05)
                y = room.y0 + fy + 0.02 if wall == "y0" else room.y1 - fy - 0.02
            else:
                y = rng.uniform(room.y0 + fy + 0.05, room.y1 - fy - 0.05)
                x = room.x0 + fx + 0.02 if wall == "x0" else room.x1 - fx - 0.02
        fp = Rect(x - fx, y - fy, x + fx, y + fy)
        if fp.overlaps(clear) or any(fp.overlaps(t.grown(0.45)) for t in taken) or not (
                room.x0 <= fp.x0 and fp.x1 <= room.x1 and room.y0 <= fp.y0 and fp.y1 <= room.y1):
            continue
        colour = _colour(rng)
        piece = len(world.pieces)
        for part_cls, c, hf in parts:
            cx, cy, cz = _turn(c, k)
            look = colour if part_cls == cls else _colour(rng)
            world.boxes.append(Box(part_cls, (x + cx, y + cy, cz), _turn_half(hf, k), look, piece=piece))
        world.pieces.append(Piece(cls, room_i, fp))
        taken.append(fp)
        return True
    return False


def _place_on_wall(world: World, cls: str, room_i: int, rng: np.random.Generator, hung: list[Rect],
                   taken: list[Rect] | None = None) -> bool:
    """A painting or a window: a thin, non-blocking box on one of the room's walls (never the door's)."""
    room, door = world.rooms[room_i], world.doors[room_i]
    for _ in range(40):
        wall, _k = _wall_choices(room, door)[int(rng.integers(0, 3))]
        w = rng.uniform(0.45, 0.7) if cls == "painting" else rng.uniform(0.4, 0.7)
        hh = rng.uniform(0.35, 0.5) if cls == "painting" else rng.uniform(0.45, 0.6)
        z = rng.uniform(1.1, 1.3) if cls == "painting" else 1.45
        t = 0.015
        if wall in ("y0", "y1"):
            x = rng.uniform(room.x0 + w + 0.1, room.x1 - w - 0.1)
            y = room.y0 + t if wall == "y0" else room.y1 - t
            centre, half = (x, y, z), (w, t, hh)
        else:
            y = rng.uniform(room.y0 + w + 0.1, room.y1 - w - 0.1)
            x = room.x0 + t if wall == "x0" else room.x1 - t
            centre, half = (x, y, z), (t, w, hh)
        fp = Rect(centre[0] - half[0], centre[1] - half[1], centre[0] + half[0], centre[1] + half[1])
        # the floor in front of it (1 m deep): nothing may stand there, or the painting could not be approached
        front = Rect(fp.x0 - (wall == "x1"), fp.y0 - (wall == "y1"), fp.x1 + (wall == "x0"), fp.y1 + (wall == "y0"))
        if any(fp.overlaps(o.grown(0.2)) for o in hung) or (taken is not None and any(front.overlaps(t) for t in taken)):
            continue
        rgba = _colour(rng, 0.1, 0.95) if cls == "painting" else (0.55, 0.75, 0.95, 1.0)
        world.boxes.append(Box(cls, centre, half, rgba, solid=False, piece=len(world.pieces)))
        world.pieces.append(Piece(cls, room_i, fp))
        hung.append(fp)
        if taken is not None and cls == "painting":
            taken.append(front)   # later furniture keeps off it too
        return True
    return False


def build_world(cfg, plan_seed: int = 0, layout_seed: int = 0, required: tuple[str, ...] = TARGET_CLASSES,
                absent: tuple[str, ...] = ()) -> World:
    """The house of ``plan_seed`` furnished by ``layout_seed``.

    Every class of ``required`` is placed at least once (in a random room); ``absent`` classes are never
    placed (an episode whose target is absent must end "not found"). A layout that cannot hold every
    required piece is drawn again (a fixed sequence of attempts: still a pure function of the seeds).
    """
    for attempt in range(20):
        world = _furnish(cfg, plan_seed, layout_seed, required, absent, attempt)
        if world is not None:
            return world
    raise RuntimeError(f"build_world: could not place {list(required)} in plan {plan_seed} / layout {layout_seed}; "
                       "make the rooms larger (world.room_width / room_depth) or the furniture fewer")


def _furnish(cfg, plan_seed: int, layout_seed: int, required, absent, attempt: int) -> World | None:
    world = build_plan(cfg, plan_seed)
    world.layout_seed = int(layout_seed)
    rng = np.random.default_rng([int(plan_seed), int(layout_seed), 2, attempt])
    n = len(world.rooms)
    taken: list[list[Rect]] = [[] for _ in range(n)]
    hung: list[list[Rect]] = [[] for _ in range(n)]
    for i in range(n):   # a window in every room
        _place_on_wall(world, "window", i, rng, hung[i])
    wanted = [c for c in required if c not in absent]
    lo, hi = (int(v) for v in cfg["extra_furniture"])
    extras = [str(c) for c in rng.choice(EXTRA_CLASSES, size=int(rng.integers(lo, hi + 1)))]
    for cls in [*wanted, *(c for c in extras if c not in absent)]:
        placed = False
        for room_i in rng.permutation(n):
            if (_place_on_wall(world, cls, int(room_i), rng, hung[room_i], taken[room_i]) if cls == "painting"
                    else _place_piece(world, cls, int(room_i), rng, taken[room_i])):
                placed = True
                break
        if not placed and cls in wanted:
            return None
    return world


def lower_piece(world: World, index: int, dz: float, lowest: float) -> bool:
    """Move piece ``index`` (a painting: its one box) down by ``dz`` metres, unless its centre would sink below
    ``lowest`` (or its bottom below the floor); whether it moved."""
    boxes = [b for b in world.boxes if b.piece == index]
    if not boxes or any(b.centre[2] - dz < max(lowest, b.half[2]) for b in boxes):
        return False
    for b in boxes:
        b.centre = (b.centre[0], b.centre[1], b.centre[2] - dz)
    return True
