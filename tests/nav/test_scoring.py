"""SPL, shortest paths and temporal consistency against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from ulrzoo.nav.scoring import shortest_path, spl, temporal_consistency
from ulrzoo.nav.world import Box, Rect, World


def test_spl_terms():
    assert spl(True, 4.0, 8.0) == 0.5       # l / max(p, l)
    assert spl(True, 4.0, 3.0) == 1.0       # a path shorter than the estimate counts as optimal
    assert spl(False, 4.0, 4.0) == 0.0


def test_shortest_path_in_an_empty_corridor_is_the_straight_distance():
    world = World(0, 0, Rect(0, -1, 10, 1), rooms=[], doors=[])
    # (1, 0) -> (9, 0): straight 8 m; (1, -0.5) -> (9, 0.5): on an 8-connected grid, 7 m straight + 1 m
    # diagonally (sqrt 2); an unreachable goal (outside) is ignored
    assert shortest_path(world, (1.0, 0.0), [(9.0, 0.0)], radius=0.2) == pytest.approx(8.0, abs=0.06)
    assert shortest_path(world, (1.0, -0.5), [(9.0, 0.5), (1.0, 5.0)], radius=0.2) == pytest.approx(
        7.0 + np.sqrt(2.0), abs=0.1)
    # a wall from y = 0 to the corridor's side at x = 5: the path must dip to y <= -0.2 (the radius) and
    # back: at least 2 * sqrt(4^2 + 0.7^2) from (1, 0.5) to (9, 0.5)
    world.boxes.append(Box("wall", (5, 0.5, 1), (0.05, 0.5, 1)))
    assert shortest_path(world, (1.0, 0.5), [(9.0, 0.5)], radius=0.2) >= 2 * np.hypot(4 - 0.25, 0.7)
    assert shortest_path(world, (1.0, 0.0), [], radius=0.2) is None


def test_temporal_consistency_counts_prediction_changes_where_the_truth_did_not_change():
    truth = [np.zeros((2, 2), np.uint8)] * 2
    p0 = np.zeros((2, 2), np.uint8)
    p1 = p0.copy()
    p1[0, 0] = 3                                  # one flicker out of four stable pixels
    assert temporal_consistency([p0, p1], truth) == 0.75
    assert temporal_consistency([p0, p0], truth) == 1.0
    assert temporal_consistency([p0], truth[:1]) is None
