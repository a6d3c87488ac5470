"""The exploration memory (frontiers on the projected floor), actuation noise, feasibility and the new scores."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.engine import Camera, Pose
from ulrzoo.nav.episode import START_CLEARANCE_M, run_episode, start_pose
from ulrzoo.nav.exploration import ExplorationMap, floor_offsets, simplify
from ulrzoo.nav.feasibility import feasible_world, world_piece_height
from ulrzoo.nav.scoring import distance_to_instances, soft_spl
from ulrzoo.nav.segmenter import OracleSegmenter
from ulrzoo.nav.world import Box, Piece, Rect, World, lower_piece

TINY = ["world.rooms=[1,1]", "world.extra_furniture=[1,2]", "protocol.world_seed=2", "render.oracle_size=48"]


def test_simplify_keeps_the_corner_and_drops_collinear_points():
    path = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 1.0), (2.0, 2.0)]
    assert simplify(path, 0.1) == [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)]
    assert simplify([(0.0, 0.0), (1.0, 0.05), (2.0, 0.0)], 0.1) == [(0.0, 0.0), (2.0, 0.0)]


def test_floor_offsets_are_the_camera_geometry():
    cam = Camera(0.8, -15.0, 90.0)
    fwd, left, below = floor_offsets(cam, 64)
    # the centre of the image looks 15 degrees down: the floor there is 0.8 / tan(15 deg) ahead, no sideways
    assert fwd[32, 32] == pytest.approx(0.8 / math.tan(math.radians(15 + math.degrees(math.atan(0.5 / 32)))), rel=1e-6)
    assert abs(left[32, 31] + left[32, 32]) < 1e-9 and left[63, 0] > 0 > left[63, 63]
    assert not below[0].any() and below[63].all()


def test_a_floor_that_runs_on_is_an_opening_and_a_wall_ahead_is_not():
    cam = Camera(0.8, -15.0, 90.0)
    m = ExplorationMap(cam, 64, range_m=2.5)
    m.walk(0.0, 0.0)
    floor = np.zeros((64, 64), bool)
    floor[24:] = True                        # floor up to the horizon: it runs on past the range
    m.observe(Pose(0.0, 0.0, 0.0), floor)
    ops = m.openings()
    assert ops and all(o.x > 1.5 for o in ops)   # ahead (+x), near the range
    got = m.next_opening((0.0, 0.0), 1.0)
    assert got is not None and got[1] and math.dist(got[1][-1], (got[0].x, got[0].y)) < 1e-9
    wall = ExplorationMap(cam, 64, range_m=2.5)
    wall.walk(0.0, 0.0)
    floor = np.zeros((64, 64), bool)
    floor[40:] = True                        # floor ends 1.4 m ahead, under a wall
    wall.observe(Pose(0.0, 0.0, 0.0), floor)
    assert wall.openings() == []
    # the second round: the sides of what one frame saw border the unseen, so the robot looks there before "not found"
    loose = wall.openings(strict=False)
    assert loose and all(o.x < 1.4 for o in loose)
    got = wall.next_opening((0.0, 0.0), 1.0)
    assert got is not None and (got[0].x, got[0].y) in {(o.x, o.y) for o in loose}


def test_an_opening_still_there_after_two_visits_is_given_up():
    m = ExplorationMap(Camera(), 64, range_m=2.5, max_attempts=2)
    m.walk(0.0, 0.0)
    floor = np.zeros((64, 64), bool)
    floor[24:] = True
    m.observe(Pose(0.0, 0.0, 0.0), floor)
    [o, *_] = m.openings()
    m.tried(o)
    assert m.openings()
    m.tried(o)
    assert all(math.dist((p.x, p.y), (o.x, o.y)) >= 1.0 for p in m.openings())


def test_the_same_seed_is_the_same_episode_and_another_seed_another_trajectory_in_the_same_house():
    cfg = load_nav_config([*TINY, "noise.oracle=true", "algorithm.max_steps=60"])
    a = run_episode(OracleSegmenter(48), cfg, "chair", "room", 0).record
    b = run_episode(OracleSegmenter(48), cfg, "chair", "room", 0).record
    c = run_episode(OracleSegmenter(48), cfg, "chair", "room", 1).record
    assert a["trajectory"] == b["trajectory"] and a["noise"] == b["noise"]
    assert a["trajectory"] != c["trajectory"] and a["noise"]["seed"] != c["noise"]["seed"]
    assert a["world"] == c["world"] and a["start_pose"] == c["start_pose"]
    assert a["noise"]["rotation_deg"] == 2.0 and a["noise"]["forward_frac"] == 0.03
    off = run_episode(OracleSegmenter(48), load_nav_config([*TINY, "algorithm.max_steps=60"]), "chair", "room", 0).record
    assert off["noise"]["rotation_deg"] == 0.0 and off["odometry_drift_m"] == 0.0   # the oracle's row: exact moves


def _one_room_world(painting_z: float) -> World:
    room = Rect(0.0, 0.0, 3.0, 3.0)
    w = World(0, 0, Rect(0.0, -1.0, 3.0, 0.0), [room], [Rect(1.0, -0.05, 2.0, 0.05)], room_side=[1])
    w.boxes.append(Box("painting", (1.5, 2.985, painting_z), (0.5, 0.015, 0.4), solid=False, piece=0))
    w.pieces.append(Piece("painting", 0, Rect(1.0, 2.97, 2.0, 3.0)))
    return w


def test_lower_piece_moves_every_box_of_the_piece_and_stops_at_the_floor_or_the_limit():
    w = _one_room_world(1.3)
    assert lower_piece(w, 0, 0.1, 0.55) and world_piece_height(w, 0) == pytest.approx(1.2)
    w = _one_room_world(0.6)
    assert not lower_piece(w, 0, 0.1, 0.55) and world_piece_height(w, 0) == pytest.approx(0.6)


def test_every_target_of_the_protocol_house_has_a_success_viewpoint():
    cfg = load_nav_config(TINY)
    fw = feasible_world(cfg, plan_seed=2)
    assert set(fw.viewpoints) == {"sofa", "chair", "table", "painting"}
    assert all(len(v) > 0 for v in fw.viewpoints.values())
    assert feasible_world(cfg, plan_seed=2) is fw   # checked once per process


def test_soft_spl_and_the_distance_to_an_instance_by_hand():
    assert soft_spl(4.0, 1.0, 8.0) == pytest.approx(0.75 * 4.0 / 8.0)
    assert soft_spl(4.0, 6.0, 8.0) == 0.0 and soft_spl(None, 1.0, 2.0) == 0.0 and soft_spl(0.0, 0.0, 1.0) == 1.0
    w = _one_room_world(1.0)
    w.pieces[0] = Piece("chair", 0, Rect(1.0, 2.0, 1.5, 2.5))
    w.boxes = [Box("chair", (1.25, 2.25, 0.4), (0.25, 0.25, 0.4), piece=0)]
    d = distance_to_instances(w, (1.25, 1.0), "chair", 0.2)
    assert d == pytest.approx(1.0, abs=0.06)   # straight up to the chair's front face, 1 m away
    assert distance_to_instances(w, (1.25, 1.0), "sofa", 0.2) is None


def _three_room_house(cfg, absent):
    """A 3-room house whose chair (if any) is in the room whose door is farthest from the corridor's x = 0 end,
    so that the robot starting there passes two other rooms' doors first: the first plan seed that has one."""
    from ulrzoo.nav.world import build_world
    for plan in range(40):
        world = build_world(cfg.world, plan, 0, required=("chair",) if "chair" not in absent else ("sofa",), absent=absent)
        order = sorted(range(len(world.rooms)), key=lambda i: world.doors[i].x0)
        holder = next(p.room for p in world.pieces if p.cls == ("sofa" if "chair" in absent else "chair"))
        if len(world.rooms) == 3 and holder == order[-1]:
            return world
    raise AssertionError("no such plan in 40 seeds")


@pytest.fixture(scope="module")
def three():
    return load_nav_config(["world.rooms=[3,3]", "world.extra_furniture=[0,1]", "algorithm.max_steps=400"])


def test_a_target_two_rooms_away_is_found(three):
    world = _three_room_house(three, absent=("sofa", "table", "painting"))
    c = world.corridor
    r = run_episode(OracleSegmenter(64), three, "chair", f"{c.x0 + 0.6},0,0", 0, world=world).record
    assert r["success"] and r["stop_reason"] == "found"
    holder = next(p.room for p in world.pieces if p.cls == "chair")
    assert world.region_of(*r["trajectory"][-1][:2]) == holder   # it went all the way there


def test_a_house_without_the_target_ends_not_found_after_entering_every_room(three):
    world = _three_room_house(three, absent=("chair",))
    c = world.corridor
    r = run_episode(OracleSegmenter(64), three, "chair", f"{c.x0 + 0.6},0,0", 0, world=world).record
    assert r["stop_reason"] == "not found" and r["steps"] < three.algorithm.max_steps
    visited = {world.region_of(x, y) for x, y, _ in r["trajectory"]}
    assert set(range(len(world.rooms))) <= visited   # every room was entered before giving up


def test_the_fixed_starts_stand_in_open_floor_in_the_targets_room():
    world = feasible_world(load_nav_config(), plan_seed=0).world   # the protocol house
    for target in ("sofa", "chair", "table", "painting"):
        room = next(p.room for p in world.pieces if p.cls == target)
        for start in ("corridor", "room"):
            p = start_pose(world, start, target, 0.2)
            gap = min(math.hypot(max(o.x0 - p.x, 0.0, p.x - o.x1), max(o.y0 - p.y, 0.0, p.y - o.y1))
                      for o in world.obstacles())
            assert gap >= 0.2 + START_CLEARANCE_M - 1e-9
            assert world.region_of(p.x, p.y) == (-1 if start == "corridor" else room)
