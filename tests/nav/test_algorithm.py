"""Algorithm 1's image procedures on hand-made masks, against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ulrzoo.data.classes import CLASS_INDEX, CLASS_NAMES
from ulrzoo.nav.algorithm import (
    Navigator,
    alignment_offset,
    class_fraction,
    detect_branches,
    floor_centreline,
    ground_distance,
    is_aligned,
    nearest_waypoint,
    pixel_to_degrees,
    reached,
    sample_waypoints,
    target_centre,
)
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.engine import Pose
from ulrzoo.nav.robot import Odometry


def trapezoid(h=40, w=40):
    """Floor widening towards the bottom: row r spans columns [20 - r//2, 19 + r//2] (a corridor in perspective)."""
    floor = np.zeros((h, w), bool)
    for r in range(h):
        half = r // 2
        floor[r, max(0, 20 - half):min(w, 20 + half)] = True
    return floor


def test_centreline_is_the_row_midpoints_from_the_bottom_up():
    floor = trapezoid()
    line = floor_centreline(floor)
    assert line.rows[0] == 39 and line.rows == sorted(line.rows, reverse=True)
    # row 39: half 19 -> columns 1..38, midpoint 19.5; row 10: columns 15..24, midpoint 19.5
    assert line.left[0] == 1 and line.right[0] == 38 and line.mid[0] == 19.5
    i = line.rows.index(10)
    assert (line.left[i], line.right[i]) == (15, 24)
    assert line.rows[-1] == 2   # rows 0 and 1 have no floor (half 0): the scan stops there


def test_centreline_follows_a_shifted_floor_and_ignores_a_disconnected_patch():
    floor = np.zeros((20, 30), bool)
    floor[10:, 0:10] = True     # the floor, on the left
    floor[0:5, 20:30] = True    # a patch above, not connected to it
    line = floor_centreline(floor)
    assert line.rows == list(range(19, 9, -1))
    assert set(line.mid) == {4.5}


def test_waypoints_every_interval_and_the_nearest_is_the_first():
    line = floor_centreline(trapezoid())
    wps = sample_waypoints(line, 10)
    assert [r for _, r in wps] == [29.0, 19.0, 9.0]   # every 10 rows above the bottom row 39
    assert nearest_waypoint(wps, 40, 40) == (19.5, 29.0)
    assert nearest_waypoint([], 40, 40) is None


def test_a_door_in_the_left_boundary_is_a_branch_and_a_straight_floor_is_not():
    floor = np.zeros((100, 100), bool)
    floor[20:, 30:70] = True            # straight corridor: boundaries are vertical lines
    line = floor_centreline(floor)
    assert detect_branches(line, 35 * 100 / 384) == []
    floor[40:55, 0:30] = True            # an opening 30 px to the left over 15 rows
    branches = detect_branches(floor_centreline(floor), 35 * 100 / 384)
    assert [b.side for b in branches] == ["left"]
    assert 40 <= branches[0].row < 55 and branches[0].deviation > 9.1


def test_alignment_and_the_forty_percent_stop():
    pred = np.zeros((10, 10), np.uint8)
    pred[:, 0:4] = 4                      # 40% chair on the left
    assert class_fraction(pred, 4) == pytest.approx(0.4)
    assert reached(pred, 4, 0.4)
    pred[0, 3] = 0                        # one pixel less: 39%
    assert not reached(pred, 4, 0.4)
    cx, _ = target_centre(pred, 4)
    assert cx == pytest.approx((10 * 0 + 10 * 1 + 10 * 2 + 9 * 3) / 39)   # the column mean of the 39 pixels
    assert alignment_offset(cx, 10) < 0 and not is_aligned(cx, 10, 0.1)
    assert is_aligned(4.5, 10, 0.0) and target_centre(pred, 9) is None


def test_pixel_offset_to_rotation_and_row_to_floor_distance():
    assert pixel_to_degrees(32, 64, 90) == pytest.approx(45.0)      # the image edge is half the field of view
    assert pixel_to_degrees(0, 64, 90) == 0.0
    # the centre row looks 15 degrees down from 0.8 m: the floor there is 0.8 / tan(15 deg) away
    assert ground_distance(31.5, 64, 0.8, -15, 90) == pytest.approx(0.8 / math.tan(math.radians(15)))
    assert ground_distance(0, 64, 0.8, -15, 90) == math.inf          # the top row is above the horizon


class _ScriptedRobot:
    """A test double of SimRobot: moves exactly (or not at all, ``blocked``), sees nothing; only counts."""

    radius = 0.2

    def __init__(self, blocked: bool = False) -> None:
        self.odometry, self.blocked, self.x, self.yaw = Odometry(), blocked, 0.0, 0.0

    def pose(self):
        return Pose(self.x, 0.0, self.yaw)

    def rotate(self, deg: float) -> None:
        self.odometry.steps += 1
        self.yaw = (self.yaw + deg) % 360

    def forward(self, m: float) -> float:
        self.odometry.steps += 1
        moved = 0.0 if self.blocked else m
        self.x += moved
        return moved

    def capture(self):
        return type("Frame", (), {"lr": None})()

    def truth(self):
        return None


class _ScriptedSegmenter:
    """A test double of a segmenter: returns the given predictions in turn (the last one from then on)."""

    size = 16

    def __init__(self, preds) -> None:
        self.class_names, self.preds = CLASS_NAMES, list(preds)

    def __call__(self, frame, robot):
        pred = self.preds.pop(0) if len(self.preds) > 1 else self.preds[0]
        return type("Seg", (), {"sr": None, "pred": pred, "seconds": 0.0})()


def _approach(preds, confirm: bool, blocked: bool = False):
    cfg = load_nav_config([f"algorithm.confirm_found={str(confirm).lower()}", "algorithm.max_align_rotations=3"])
    robot = _ScriptedRobot(blocked)
    chair = np.full((16, 16), CLASS_INDEX["chair"], np.int64)
    nav = Navigator(robot, _ScriptedSegmenter([p(chair) for p in preds]), "chair", cfg.algorithm)
    return nav.object_goal_navigation([(0.0, chair)]), robot


def test_a_one_frame_claim_is_confirmed_by_one_more_step_before_found():
    fluke, empty = (lambda c: c), (lambda c: np.zeros_like(c))
    assert _approach([fluke, empty], confirm=False)[0] == "found"            # the paper's rule: one frame decides
    outcome, robot = _approach([fluke, empty], confirm=True)
    assert outcome == "lost" and robot.x == pytest.approx(0.2)               # the step's frame did not show it
    outcome, robot = _approach([fluke, fluke], confirm=True)
    assert outcome == "found" and robot.x == pytest.approx(0.2) and robot.odometry.steps == 1
    outcome, robot = _approach([fluke, empty], confirm=True, blocked=True)
    assert outcome == "found" and robot.x == 0.0                              # as close as it gets: the claim stands


def test_a_target_seen_only_at_the_frames_edges_ends_the_approach_lost_not_at_the_budget():
    """An occluded sliver at the left edge, then at the right, again and again: each turn towards it loses it.
    The approach gives up after a full turn's rotations without a move forward."""
    def left(c):
        p = np.zeros_like(c)
        p[8:, :1] = c[8:, :1]
        return p

    def right(c):
        return left(c)[:, ::-1]

    outcome, robot = _approach([left, right] * 100, confirm=True)
    assert outcome == "lost" and robot.x == 0.0 and robot.odometry.steps == 3   # max_align_rotations=3, then give up
