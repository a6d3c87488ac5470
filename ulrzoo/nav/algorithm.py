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


# ------------------------------------------------------------------------------------------ the loop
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

    Args:
        robot: a SimRobot (``capture``/``rotate``/``forward``/``pose``, and ``truth`` for the record).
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
        self.looks: list[Look] = []
        self.waypoints: list[tuple[float, float]] = []
        self.recovered_at: list[tuple[float, float]] = []
        self.size = int(segmenter.size)
        self.px = self.size / float(cfg["reference_size"])   # pixel constants are given at 384
        self.planning_seconds = 0.0
        self.camera = (float(camera_height), float(pitch_deg), float(vfov_deg))

    # --- robot calls under the budget ------------------------------------------------------------
    def _spend(self) -> None:
        if self.robot.odometry.steps >= int(self.cfg["max_steps"]):
            raise BudgetExhausted

    def _rotate(self, deg: float) -> None:
        self._spend()
        self.robot.rotate(deg)

    def _forward(self, m: float) -> float:
        self._spend()
        return self.robot.forward(m)

    def look(self, phase: str) -> np.ndarray:
        frame = self.robot.capture()
        seg = self.segmenter(frame, self.robot)
        p = self.robot.pose()
        self.looks.append(Look(phase, (p.x, p.y, p.yaw), frame.lr, seg.sr, seg.pred, self.robot.truth(), seg.seconds))
        return seg.pred

    # --- the three procedures ------------------------------------------------------------------
    def semantic_recovery(self) -> list[tuple[float, np.ndarray]]:
        """A 360-degree turn, one segmented frame every 360/N degrees -> [(heading, prediction)]."""
        n = int(self.cfg["recovery_frames"])
        p = self.robot.pose()
        self.recovered_at.append((p.x, p.y))
        frames = []
        for _ in range(n):
            frames.append((self.robot.pose().yaw, self.look("recovery")))
            self._rotate(360.0 / n)
        return frames

    def seen(self, frames) -> set[int]:
        least = float(self.cfg["min_target_pixels"])
        return {c for _, pred in frames for c in np.unique(pred).tolist() if class_fraction(pred, c) >= least}

    def _turn_to(self, heading: float) -> None:
        delta = (heading - self.robot.pose().yaw + 180.0) % 360.0 - 180.0
        if abs(delta) > 1e-6:
            self._rotate(delta)

    def object_goal_navigation(self, frames) -> str:
        """Face the recovery frame that shows most of the target, then: rotate in fixed steps until the
        target's centre is on the centreline, move forward, until it covers the stop fraction.
        -> "found", "lost" (a full turn without the target) or "blocked" (bumped three times running)."""
        heading, _ = max(frames, key=lambda hp: class_fraction(hp[1], self.target))
        self._turn_to(heading)
        step, tol = float(self.cfg["align_step_deg"]), float(self.cfg["align_tolerance"])
        lost = blocked = 0
        turn = step          # the way to search when the target leaves the view: where it was last seen
        while True:
            pred = self.look("approach")
            if reached(pred, self.target, float(self.cfg["stop_fraction"])):
                return "found"
            centre = target_centre(pred, self.target)
            if centre is None:
                lost += 1
                if lost > int(self.cfg["max_align_rotations"]):
                    return "lost"
                self._rotate(turn)
                continue
            lost = 0
            if not is_aligned(centre[0], pred.shape[1], tol):
                turn = -step if alignment_offset(centre[0], pred.shape[1]) > 0 else step
                self._rotate(turn)
                continue
            if self._forward(float(self.cfg["approach_m"])) < 1e-3:
                # a bump (added: the paper's robot had bumpers): step aside, alternating sides, and re-align
                blocked += 1
                if blocked > int(self.cfg["max_bumps"]):
                    return "blocked"
                side = 1.0 if blocked % 2 else -1.0
                self._rotate(side * float(self.cfg["sidestep_deg"]))
                self._forward(float(self.cfg["sidestep_m"]))
                self._rotate(-side * float(self.cfg["sidestep_deg"]))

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

    def floor_based_navigation(self, frames) -> tuple[float, float, float] | None:
        """The recovery frame to leave by. Each frame with a valid waypoint proposes a destination: the
        centreline's far end on the floor (its distance from the camera geometry, capped at ``explore_m``),
        in the waypoint's direction. Destinations within ``novelty_m`` of a place already visited (a recovery
        point or any point of the path) are
        not valid (added: a memory, so that a fully explored house ends "not found"). Preferred: branches
        (openings into new areas), then the destination farthest from every place recovered from.
        -> (heading, world x, world y) of the destination, or None ("not found")."""
        p = self.robot.pose()
        cap, novelty = float(self.cfg["explore_m"]), float(self.cfg["novelty_m"])
        best, best_score = None, -math.inf
        for heading, pred in frames:
            plan = self.plan_waypoint(pred)
            if plan is None:
                continue
            turn, branch = plan
            line = floor_centreline(pred == self.floor)
            reach = min(cap, ground_distance(line.rows[-1], pred.shape[0], *self.camera))
            h = heading - turn
            dest = (p.x + reach * math.cos(math.radians(h)), p.y + reach * math.sin(math.radians(h)))
            clearance = min(math.dist(dest, q) for q in self._visited())
            if clearance < novelty:
                continue   # leads back to where the robot has already looked around
            score = clearance + (float(self.cfg["branch_bonus_m"]) if branch else 0.0)
            if score > best_score:
                best, best_score = (h, *dest), score
        return best

    def _visited(self) -> list[tuple[float, float]]:
        """Places already seen from: where recoveries were made and every point of the path so far."""
        return self.recovered_at + [(x, y) for x, y, _ in self.robot.odometry.trajectory]

    def move_to(self, goal: tuple[float, float, float]) -> None:
        """MoveTo(w): face the waypoint, then up to ``max_floor_moves`` moves, each re-planned on a fresh
        frame's floor (rotate by the waypoint's offset, move forward)."""
        heading, gx, gy = goal
        self.waypoints.append((gx, gy))
        self._turn_to(heading)
        p0 = self.robot.pose()
        try:
            self._move_towards(gx, gy)
        finally:
            p1 = self.robot.pose()
            if math.dist((p0.x, p0.y), (p1.x, p1.y)) < 0.5 * float(self.cfg["floor_move_m"]):
                self.recovered_at.append((gx, gy))   # unreachable from here: do not pick it again

    def _move_towards(self, gx: float, gy: float) -> None:
        for _ in range(int(self.cfg["max_floor_moves"])):
            p = self.robot.pose()
            if math.dist((p.x, p.y), (gx, gy)) < 0.5 * float(self.cfg["floor_move_m"]):
                return
            plan = self.plan_waypoint(self.look("floor"))
            if plan is None:
                return
            turn, _ = plan
            if abs(turn) > 1.0:
                self._rotate(-turn)
            if self._forward(float(self.cfg["floor_move_m"])) < 1e-3:
                return

    def run(self) -> Outcome:
        """Algorithm 1, until found, "not found" or the step budget."""
        t0 = time.perf_counter()
        reason = "step budget"
        try:
            frames = self.semantic_recovery()
            skip_goal = False
            while True:
                if self.target in self.seen(frames) and not skip_goal:
                    if self.object_goal_navigation(frames) == "found":
                        reason = "found"
                        break
                    frames = self.semantic_recovery()   # lost or blocked: look around, explore on
                    skip_goal = True
                    continue
                skip_goal = False
                goal = self.floor_based_navigation(frames)
                if goal is None:
                    reason = "not found"
                    break
                self.move_to(goal)
                frames = self.semantic_recovery()
        except BudgetExhausted:
            pass
        total = time.perf_counter() - t0
        model = sum(lk.model_seconds for lk in self.looks)
        self.planning_seconds = max(0.0, total - model - self.robot.render_seconds)
        return Outcome(reason == "found", reason, self.looks, self.waypoints, self.planning_seconds)
