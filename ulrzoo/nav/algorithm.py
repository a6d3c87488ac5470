"""The paper's Algorithm 1 (object-goal navigation from segmented frames) and its three procedures.

    S = SemanticRecovery()
    while target not in S:
        w = FloorBasedNavigation(); if w is None: return "not found"
        MoveTo(w); S = SemanticRecovery()
    ObjectGoalNavigation(S, target); return "found"

The image procedures are pure functions of label maps (tested on hand-made masks): the floor centreline,
waypoints, branch detection, alignment, the 40% stop. :class:`Navigator` runs them on a robot. Added to the
paper (its robot had bumpers and a battery): a step budget, bump handling, and a memory of the places
already recovered from, so that "no valid waypoint" (every way leads somewhere already seen) ends the
search with "not found" instead of a loop. Pixel constants are given at the paper's 384 output size and
scaled to the segmenter's output size.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.engine import Camera, Pose
from ulrzoo.nav.exploration import ExplorationMap, Opening


# ------------------------------------------------------------------------------------ image procedures
def class_fraction(pred: np.ndarray, cls: int) -> float:
    """Fraction of the image labelled ``cls``."""
    return float((np.asarray(pred) == cls).mean())


def target_centre(pred: np.ndarray, cls: int) -> tuple[float, float] | None:
    """(column, row) centroid of the target's pixels, None when absent."""
    rows, cols = np.nonzero(np.asarray(pred) == cls)
    if rows.size == 0:
        return None
    return float(cols.mean()), float(rows.mean())


def alignment_offset(cx: float, width: int) -> float:
    """Signed horizontal offset of a column from the image's vertical centreline, as a fraction of the width
    (positive: right of it)."""
    return (cx - (width - 1) / 2) / width


def is_aligned(cx: float, width: int, tolerance: float) -> bool:
    return abs(alignment_offset(cx, width)) <= tolerance


def reached(pred: np.ndarray, cls: int, stop_fraction: float) -> bool:
    """The paper's stop (and success) rule: the target covers at least ``stop_fraction`` of the image."""
    return class_fraction(pred, cls) >= stop_fraction


def _runs(row: np.ndarray) -> list[tuple[int, int]]:
    """[start, end] (inclusive) of the True runs of a boolean row."""
    padded = np.concatenate([[False], row, [False]]).astype(np.int8)
    d = np.diff(padded)
    return list(zip(np.nonzero(d == 1)[0].tolist(), (np.nonzero(d == -1)[0] - 1).tolist()))


@dataclass
class Centreline:
    """The floor's centreline, bottom row first: for each row, the row index, the floor run's left and right
    boundary columns and their midpoint."""

    rows: list[int] = field(default_factory=list)
    left: list[int] = field(default_factory=list)
    right: list[int] = field(default_factory=list)

    @property
    def mid(self) -> list[float]:
        return [(a + b) / 2 for a, b in zip(self.left, self.right)]

    def __len__(self) -> int:
        return len(self.rows)


def floor_centreline(floor: np.ndarray) -> Centreline:
    """Row-wise scan from the bottom up: in each row, the floor run that continues the previous row's run
    (the one containing, else nearest to, the previous midpoint); its midpoint joins the centreline. The scan
    stops at the first row without floor connected to the rows below."""
    floor = np.asarray(floor, dtype=bool)
    h, w = floor.shape
    line = Centreline()
    prev_mid = (w - 1) / 2
    prev_run = None
    for r in range(h - 1, -1, -1):
        runs = _runs(floor[r])
        if prev_run is not None:   # connected to the run below
            runs = [(a, b) for a, b in runs if a <= prev_run[1] + 1 and b >= prev_run[0] - 1]
        if not runs:
            if prev_run is None:
                continue   # no floor yet at the very bottom (e.g. an obstacle right in front): keep scanning
            break
        a, b = min(runs, key=lambda ab: 0 if ab[0] <= prev_mid <= ab[1] else min(abs(ab[0] - prev_mid), abs(ab[1] - prev_mid)))
        line.rows.append(r)
        line.left.append(a)
        line.right.append(b)
        prev_mid, prev_run = (a + b) / 2, (a, b)
    return line


def sample_waypoints(line: Centreline, interval: float) -> list[tuple[float, float]]:
    """(column, row) points of the centreline every ``interval`` rows, counted from its bottom row (that row
    itself is where the robot stands and is not a waypoint)."""
    step = max(1, int(round(interval)))
    return [(line.mid[i], float(line.rows[i])) for i in range(step, len(line), step)]


def nearest_waypoint(waypoints: list[tuple[float, float]], width: int, height: int) -> tuple[float, float] | None:
    """The waypoint nearest the robot, i.e. the bottom centre of the image."""
    if not waypoints:
        return None
    rx, ry = (width - 1) / 2, float(height - 1)
    return min(waypoints, key=lambda p: (p[0] - rx) ** 2 + (p[1] - ry) ** 2)


@dataclass(frozen=True)
class Branch:
    side: str          # "left" or "right"
    row: int           # the row of the largest deviation
    deviation: float   # pixels, outward from the fitted line


def detect_branches(line: Centreline, threshold: float) -> list[Branch]:
    """Fit the left and the right floor boundaries with a line each (least squares, column against row);
    a branch (an opening into a new area) is where the boundary leaves its line outward by more than
    ``threshold`` pixels. At most one branch per side: the row of the largest deviation."""
    if len(line) < 3:
        return []
    rows = np.asarray(line.rows, dtype=float)
    out = []
    for side, cols, outward in (("left", line.left, -1.0), ("right", line.right, 1.0)):
        cols = np.asarray(cols, dtype=float)
        slope, intercept = np.polyfit(rows, cols, 1)
        dev = (cols - (slope * rows + intercept)) * outward
        i = int(np.argmax(dev))
        if dev[i] > threshold:
            out.append(Branch(side, int(rows[i]), float(dev[i])))
    return out


def pixel_to_degrees(dx: float, width: int, hfov_deg: float) -> float:
    """Rotation (degrees, positive = to the right) that brings a column ``dx`` pixels right of the centre
    onto the centreline, for a pinhole camera with horizontal field of view ``hfov_deg``."""
    return math.degrees(math.atan(dx / (width / 2) * math.tan(math.radians(hfov_deg) / 2)))


def ground_distance(row: float, height: int, camera_height: float, pitch_deg: float, vfov_deg: float) -> float:
    """Distance (m) along the floor to the point seen at image ``row`` (0 = top), for a pinhole camera at
    ``camera_height`` pitched by ``pitch_deg`` (negative: down); inf at or above the horizon."""
    below = -math.radians(pitch_deg) + math.atan((row - (height - 1) / 2) / (height / 2) * math.tan(math.radians(vfov_deg) / 2))
    return camera_height / math.tan(below) if below > 1e-6 else math.inf


def floor_point(camera: Camera, pose: Pose, col: float, row: float, size: int,
                cap_m: float = math.inf) -> tuple[float, float, float] | None:
    """World (x, y) of the floor point seen at pixel (``col``, ``row``) of a ``size`` frame taken at ``pose``, and
    its horizontal distance from the robot; at most ``cap_m`` away (a farther point is pulled in along its ray).
    None when the pixel looks at or above the horizon. The camera's own pinhole geometry (Camera.ray_through)."""
    u, v = (col + 0.5) / size * 2 - 1, 1 - (row + 0.5) / size * 2
    origin, d = camera.ray_through(pose, u, v)
    if d[2] > -1e-6:
        return None
    s = -origin[2] / d[2]
    dx, dy = s * d[0], s * d[1]
    r = math.hypot(dx, dy)
    if r > cap_m:
        dx, dy, r = dx * cap_m / r, dy * cap_m / r, cap_m
    return float(origin[0] + dx), float(origin[1] + dy), float(r)


# ------------------------------------------------------------------------------------------ the loop
# The house's shell: the floor never runs on behind these (the exploration map's openings; everything else is
# furniture, which the floor can go on behind).
STRUCTURE = ("background", "floor", "wall", "ceiling", "window", "painting")


class BudgetExhausted(Exception):
    """The step budget ran out."""


@dataclass
class Look:
    """One segmented frame of an episode."""

    phase: str                      # recovery | approach | floor
    pose: tuple[float, float, float]
    lr: np.ndarray | None
    sr: np.ndarray | None
    pred: np.ndarray
    truth: np.ndarray
    model_seconds: float


@dataclass
class Outcome:
    found: bool                     # the algorithm's claim ("found" / otherwise)
    reason: str                     # found | not found | step budget
    looks: list[Look]
    waypoints: list[tuple[float, float]]   # world points the robot headed for (MoveTo)
    planning_seconds: float


class Navigator:
    """Algorithm 1 on a robot with a segmenter, for one target class.

    The paper's three procedures, with what it leaves open filled in (docs/NAV.md, "Ours"): the exploration
    map of :mod:`ulrzoo.nav.exploration` (every frame projected onto the floor; openings, and routes over the seen
    floor), a full recovery turn only at a new place (``recovery: new_place``; ``every_move`` is the paper read
    literally), a target seen in any frame approached at once, a step budget, and an approach that goes round
    (the map's route) or backs off and comes from another side when bumping gains nothing.

    Args:
        robot: a SimRobot (``capture``/``rotate``/``forward``/``pose``, and ``truth`` for the record). ``pose()``
            is what the robot believes (its odometry); the navigator never sees the true pose.
        segmenter: Frame, robot -> Segmentation; ``class_names`` says what its ids mean.
        target: a class name the segmenter predicts.
        cfg: the ``algorithm`` node of conf/nav.
    """

    def __init__(self, robot, segmenter, target: str, cfg, camera_height: float = 0.8, pitch_deg: float = -15.0,
                 vfov_deg: float = 90.0) -> None:
        names = tuple(segmenter.class_names)
        if target not in names:
            raise ConfigError(f"nav: unknown target class {target!r}; the segmenter predicts {list(names)} "
                              "(the protocol's targets are sofa, chair, table, painting)")
        self.robot, self.segmenter, self.cfg = robot, segmenter, cfg
        self.target, self.floor = names.index(target), names.index("floor")
        # what the floor can run on behind (not the house's shell: walls and what hangs on them)
        self.furniture = [i for i, n in enumerate(names) if n not in STRUCTURE]
        self.looks: list[Look] = []
        self.waypoints: list[tuple[float, float]] = []
        self.recovered_at: list[tuple[float, float]] = []
        self.approached_from: list[tuple[float, float]] = []
        self.size = int(segmenter.size)
        self.px = self.size / float(cfg["reference_size"])   # pixel constants are given at 384
        self.planning_seconds = 0.0
        self.camera = Camera(float(camera_height), float(pitch_deg), float(vfov_deg))
        self.map = ExplorationMap(self.camera, self.size, radius=float(getattr(robot, "radius", 0.2)),
                                  range_m=float(cfg["map_range_m"]), min_opening_m=float(cfg["min_opening_m"]),
                                  max_attempts=int(cfg["max_attempts"]))
        p = robot.pose()
        self.map.walk(p.x, p.y)

    # --- robot calls under the budget ------------------------------------------------------------
    def _spend(self) -> None:
        if self.robot.odometry.steps >= int(self.cfg["max_steps"]):
            raise BudgetExhausted

    def _rotate(self, deg: float) -> None:
        self._spend()
        self.robot.rotate(deg)

    def _forward(self, m: float) -> float:
        self._spend()
        moved = self.robot.forward(m)
        p = self.robot.pose()
        self.map.walk(p.x, p.y)
        if moved < float(m) - 0.03:
            self.map.bumped(p)
        return moved

    def _here(self) -> tuple[float, float]:
        p = self.robot.pose()
        return (p.x, p.y)

    def look(self, phase: str) -> np.ndarray:
        frame = self.robot.capture()
        seg = self.segmenter(frame, self.robot)
        p = self.robot.pose()
        self.looks.append(Look(phase, (p.x, p.y, p.yaw), frame.lr, seg.sr, seg.pred, self.robot.truth(), seg.seconds))
        self.map.observe(p, seg.pred == self.floor, np.isin(seg.pred, self.furniture))
        return seg.pred

    # --- the three procedures ------------------------------------------------------------------
    def semantic_recovery(self) -> list[tuple[float, np.ndarray]]:
        """A 360-degree turn, one segmented frame every 360/N degrees -> [(heading, prediction)]."""
        n = int(self.cfg["recovery_frames"])
        self.recovered_at.append(self._here())
        frames = []
        for _ in range(n):
            frames.append((self.robot.pose().yaw, self.look("recovery")))
            self._rotate(360.0 / n)
        return frames

    def in_view(self, pred: np.ndarray) -> bool:
        """The target "is in S": it covers at least ``min_target_pixels`` of the frame."""
        return class_fraction(pred, self.target) >= float(self.cfg["min_target_pixels"])

    def seen(self, frames) -> set[int]:
        least = float(self.cfg["min_target_pixels"])
        return {c for _, pred in frames for c in np.unique(pred).tolist() if class_fraction(pred, c) >= least}

    def _turn_to(self, heading: float) -> None:
        delta = (heading - self.robot.pose().yaw + 180.0) % 360.0 - 180.0
        if abs(delta) > 1e-6:
            self._rotate(delta)

    def _face(self, point: tuple[float, float]) -> None:
        x, y = self._here()
        if math.dist((x, y), point) > 1e-6:
            self._turn_to(math.degrees(math.atan2(point[1] - y, point[0] - x)))

    def object_goal_navigation(self, frames) -> str:
        """Face the frame that shows most of the target, then: rotate in fixed steps until the target's centre
        is on the centreline, move forward, until it covers the stop fraction. A bump steps aside (alternating
        sides) and re-aligns; when bumps stop gaining coverage (``stale_bumps`` running), the robot takes the
        map's route round (:meth:`_go_round`), else backs off and comes from another side (``reposition_m``).
        -> "found", "lost" (``max_align_rotations`` rotations without a move forward) or "blocked"
        (``max_bumps`` bumps)."""
        self.approached_from.append(self._here())
        heading, _ = max(frames, key=lambda hp: class_fraction(hp[1], self.target))
        self._turn_to(heading)
        step, tol = float(self.cfg["align_step_deg"]), float(self.cfg["align_tolerance"])
        turns = bumps = stale = 0   # turns: rotations since the last move forward
        best = 0.0
        turn = step          # the way to search when the target leaves the view: where it was last seen
        while True:
            pred = self.look("approach")
            cover = class_fraction(pred, self.target)
            if cover >= float(self.cfg["stop_fraction"]):
                if not self.cfg["confirm_found"] or self._confirmed():
                    return "found"
                turns = 0   # the confirming step moved forward
                continue
            centre = target_centre(pred, self.target)
            if centre is not None and is_aligned(centre[0], pred.shape[1], tol):
                if self._forward(float(self.cfg["approach_m"])) >= 1e-3:
                    turns = 0
                    continue
            else:
                # A full turn's rotations with no move forward give up: the target gone from view, or one seen
                # only at the frame's edge (an occluded sliver) that each turn towards it loses again.
                turns += 1
                if turns > int(self.cfg["max_align_rotations"]):
                    return "lost"
                if centre is not None:
                    turn = -step if alignment_offset(centre[0], pred.shape[1]) > 0 else step
                self._rotate(turn)
                continue
            # a bump (added: the paper's robot had bumpers)
            bumps += 1
            if bumps > int(self.cfg["max_bumps"]):
                return "blocked"
            stale = 0 if cover > best + 0.02 else stale + 1
            best = max(best, cover)
            side = 1.0 if bumps % 2 else -1.0
            if stale >= int(self.cfg["stale_bumps"]):
                stale = 0
                if not self._go_round(pred):
                    self._reposition(side)
            else:
                self._rotate(side * float(self.cfg["sidestep_deg"]))
                self._forward(float(self.cfg["sidestep_m"]))
                self._rotate(-side * float(self.cfg["sidestep_deg"]))

    def _confirmed(self) -> bool:
        """The stop fraction was reached: one more ``approach_m`` forward and a fresh frame must show it too (ours).
        A 16x16 segmenter overstates a blob seen from afar, and one frame's claim ends the episode; a blocked step
        means the robot is as close as it can get, and the claim stands."""
        if self._forward(float(self.cfg["approach_m"])) < 1e-3:
            return True
        return class_fraction(self.look("approach"), self.target) >= float(self.cfg["stop_fraction"])

    def _go_round(self, pred: np.ndarray) -> bool:
        """Bumping gains nothing: take the map's route to where the floor ends under the target (the floor
        point in the column of its centre), then face the target again. Whether there was such a route."""
        centre = target_centre(pred, self.target)
        if centre is None:
            return False
        col = int(round(centre[0]))
        rows = np.nonzero(pred[:, col] == self.floor)[0]
        if rows.size == 0:
            return False
        p = self.robot.pose()
        goal = floor_point(self.camera, p, col, float(rows.min()), self.size, float(self.cfg["map_range_m"]))
        if goal is None:
            return False
        route = self.map.route_to(self._here(), goal[:2])
        if not route:
            return False
        for point in route:
            self._face(point)
            if self._forward(math.dist(self._here(), point)) < 1e-3:
                break
        self._face(goal[:2])
        return True

    def _reposition(self, side: float) -> None:
        """Back off and come at the target from another side: turn round, move back ``reposition_m``, go
        ``reposition_m`` sideways, and face where the target was (a metre ahead of the bump)."""
        p = self.robot.pose()
        aim = (p.x + math.cos(math.radians(p.yaw)), p.y + math.sin(math.radians(p.yaw)))
        d = float(self.cfg["reposition_m"])
        self._rotate(180.0)
        self._forward(d)
        self._rotate(-side * 90.0)
        self._forward(d)
        self._face(aim)

    def plan_waypoint(self, pred: np.ndarray) -> tuple[float, bool] | None:
        """FloorBasedNavigation on one frame: the rotation (degrees, + = right) towards the nearest waypoint
        of the floor centreline, and whether the floor shows a branch; None without a waypoint."""
        line = floor_centreline(pred == self.floor)
        wps = sample_waypoints(line, float(self.cfg["waypoint_interval_px"]) * self.px)
        w = nearest_waypoint(wps, pred.shape[1], pred.shape[0])
        if w is None:
            return None
        dx = w[0] - (pred.shape[1] - 1) / 2
        branch = bool(detect_branches(line, float(self.cfg["branch_px"]) * self.px))
        return pixel_to_degrees(dx, pred.shape[1], float(self.cfg["hfov_deg"])), branch

    def note_branches(self, frames) -> None:
        """The paper's branch rule on the frames taken here: where a frame's floor boundary leaves its fitted line
        by ``branch_px``, the floor point there (at most ``explore_m`` away) marks a branch; openings near one are
        preferred."""
        x, y = self._here()
        for heading, pred in frames:
            line = floor_centreline(pred == self.floor)
            for b in detect_branches(line, float(self.cfg["branch_px"]) * self.px):
                i = line.rows.index(b.row)
                col = line.left[i] if b.side == "left" else line.right[i]
                p = floor_point(self.camera, Pose(x, y, heading), col, b.row, self.size, float(self.cfg["explore_m"]))
                if p is not None:
                    self.map.add_branch(p[0], p[1])

    def floor_based_navigation(self, frames) -> tuple[Opening, list[tuple[float, float]]] | None:
        """The opening to leave by: the nearest along the seen floor (branches preferred by
        ``branch_bonus_m``), with the route there. None: no opening is left ("not found")."""
        self.note_branches(frames)
        return self.map.next_opening(self._here(), float(self.cfg["branch_bonus_m"]))

    def _new_place(self) -> bool:
        here = self._here()
        return all(math.dist(here, q) >= float(self.cfg["novelty_m"]) for q in self.recovered_at)

    def move_to(self, opening: Opening, route: list[tuple[float, float]]) -> list[tuple[float, np.ndarray]]:
        """MoveTo(w): along the planned route to the opening (a look after each leg), then the paper's floor
        moves on into what lies beyond it. -> the frames to decide on next: a frame that showed the target,
        else a recovery turn if this is a new place (or after every move: ``recovery: every_move``), else none."""
        self.waypoints.append((opening.x, opening.y))
        for _ in range(int(self.cfg["max_replans"]) + 1):   # a bump marks the map; the route is planned again
            bumped = False
            for point in route:
                self._face(point)
                leg = math.dist(self._here(), point)
                bumped = self._forward(leg) < leg - 0.03
                pred = self.look("floor")
                if self.in_view(pred):
                    return [(self.robot.pose().yaw, pred)]
                if bumped:
                    break
            if not bumped:
                break
            route = self.map.route_to(self._here(), (opening.x, opening.y), within_m=0.3) or []
            if not route:
                break
        self.map.tried(opening)   # if it is still an opening after this visit, the next visit is its last
        spotted = self._move_on()
        if spotted is not None:
            return [spotted]
        if str(self.cfg["recovery"]) == "every_move" or self._new_place():
            return self.semantic_recovery()
        return []

    def _move_on(self) -> tuple[float, np.ndarray] | None:
        """The paper's floor moves: up to ``max_floor_moves`` moves of ``floor_move_m``, each re-planned on a
        fresh frame's floor centreline (rotate by the nearest waypoint's offset, move forward); a waypoint
        turning more than ``max_waypoint_turn_deg`` from the heading the robot came in on is not taken.
        -> (heading, frame) of a frame in which the target is in view (the approach starts at once), else None."""
        heading = self.robot.pose().yaw
        for _ in range(int(self.cfg["max_floor_moves"])):
            pred = self.look("floor")
            if self.in_view(pred):
                return self.robot.pose().yaw, pred
            plan = self.plan_waypoint(pred)
            if plan is None:
                return None
            yaw = self.robot.pose().yaw - plan[0]
            if abs((yaw - heading + 180.0) % 360.0 - 180.0) > float(self.cfg["max_waypoint_turn_deg"]):
                return None
            if abs(plan[0]) > 1.0:
                self._rotate(-plan[0])
            if self._forward(float(self.cfg["floor_move_m"])) < 1e-3:
                return None
        return None

    def run(self) -> Outcome:
        """Algorithm 1, until found, "not found" or the step budget."""
        t0 = time.perf_counter()
        reason = "step budget"
        try:
            frames = self.semantic_recovery()
            while True:
                here = self._here()
                tried_here = any(math.dist(here, q) < float(self.cfg["novelty_m"]) for q in self.approached_from)
                if frames and self.target in self.seen(frames) and not tried_here:
                    if self.object_goal_navigation(frames) == "found":
                        reason = "found"
                        break
                    # lost or blocked: explore on from here (a look around if this is a new place)
                    frames = self.semantic_recovery() if self._new_place() else []
                    continue
                goal = self.floor_based_navigation(frames)
                if goal is None:
                    reason = "not found"
                    break
                frames = self.move_to(*goal)
        except BudgetExhausted:
            pass
        total = time.perf_counter() - t0
        model = sum(lk.model_seconds for lk in self.looks)
        self.planning_seconds = max(0.0, total - model - self.robot.render_seconds)
        return Outcome(reason == "found", reason, self.looks, self.waypoints, self.planning_seconds)
