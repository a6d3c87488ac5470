"""The robot protocol (what the navigation code may ask of a robot) and its simulator implementation.

A robot gives ``capture()`` (the frame as its camera delivers it), ``rotate(deg)``, ``forward(m)`` and
``pose()``. In privacy mode :class:`SimRobot` renders the HR view, reduces it with the model's own
degradation and drops it: only the ULR frame leaves :meth:`SimRobot.capture`. The ground truth of the last
frame (``truth()``) exists only in simulation: it scores success and feeds the oracle segmenter.

A real robot implements the same four calls; docs/NAV.md sketches a ROS 2 node (``cmd_vel`` out, a camera
topic in).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.engine import Engine, Pose
from ulrzoo.nav.world import World, circle_hits

__all__ = ["ActuationNoise", "Frame", "Odometry", "Pose", "Robot", "SimRobot", "check_start", "circle_hits"]


@dataclass
class Frame:
    """What the camera delivers: the ULR frame (privacy mode) or the HR frame (a full-resolution model)."""

    lr: np.ndarray | None = None   # (h, w, 3) uint8
    hr: np.ndarray | None = None   # (H, W, 3) uint8; None in privacy mode


class Robot(Protocol):
    def capture(self) -> Frame: ...
    def rotate(self, deg: float) -> None: ...
    def forward(self, m: float) -> float: ...   # the distance actually moved (a bump stops it early)
    def pose(self) -> Pose: ...


@dataclass(frozen=True)
class ActuationNoise:
    """What varies between two runs of one trial on a real robot (conf/nav ``noise``): each rotation turns by the
    command plus a Gaussian error of ``rotation_deg`` (sd, degrees), each forward move goes its distance times
    1 + a Gaussian error of ``forward_frac`` (sd). The robot's odometry believes the commands, so its pose drifts
    from the true one. ``seed`` draws the errors (the protocol seeds it per repeat); all zero: exact moves."""

    rotation_deg: float = 0.0
    forward_frac: float = 0.0
    seed: int = 0


@dataclass
class Odometry:
    steps: int = 0
    rotations: int = 0
    forwards: int = 0
    collisions: int = 0
    path_length: float = 0.0
    trajectory: list[tuple[float, float, float]] = field(default_factory=list)


class SimRobot:
    """The simulated robot on an :class:`~ulrzoo.nav.engine.Engine` (any: it asks only the protocol).

    Args:
        engine: the world on the engine: ``render`` makes the camera's frames, ``collides`` stops ``forward``.
        start: the start pose; refused (ConfigError) when the robot would overlap a wall or furniture.
        render_size: side of the rendered HR view.
        degrade: HR uint8 image -> ULR uint8 frame (the model's own degradation); required in privacy mode.
        privacy: deliver only the ULR frame (default); False delivers the HR frame (full-resolution models).
        radius: the robot's collision circle (m); collision_step: forward() moves in steps of this size.
        noise: actuation noise (:class:`ActuationNoise`); ``pose()`` is then the odometry's belief, while the
            camera and the bumper see the true pose (``true_pose()``, simulation only).
    """

    def __init__(self, engine: Engine, start: Pose, render_size: int, degrade: Callable[[np.ndarray], np.ndarray] | None,
                 privacy: bool = True, radius: float = 0.2, collision_step: float = 0.02,
                 noise: ActuationNoise | None = None) -> None:
        if privacy and degrade is None:
            raise ValueError("SimRobot: privacy mode needs the degradation that makes the ULR frame")
        self.engine, self.world = engine, engine.world
        self.render_size, self.degrade, self.privacy = int(render_size), degrade, bool(privacy)
        self.radius, self.collision_step = float(radius), float(collision_step)
        check_start(self.world, start, self.radius)
        self._pose = start   # what the odometry believes
        self._true = start   # where the robot is
        self.noise = noise or ActuationNoise()
        self._rng = np.random.default_rng([int(self.noise.seed), 7])
        self._truth: np.ndarray | None = None
        self.odometry = Odometry(trajectory=[(start.x, start.y, start.yaw)])
        self.render_seconds = 0.0

    # --- the protocol ------------------------------------------------------------------------
    def pose(self) -> Pose:
        return self._pose

    def capture(self) -> Frame:
        t = time.perf_counter()
        rgb, labels = self.engine.render(self._true, self.render_size)
        self._truth = labels
        if self.privacy:
            lr = self.degrade(rgb)
            del rgb   # the HR view goes no further than its degradation
            frame = Frame(lr=lr)
        else:
            frame = Frame(lr=self.degrade(rgb) if self.degrade else None, hr=rgb)
        self.render_seconds += time.perf_counter() - t
        return frame

    def rotate(self, deg: float) -> None:
        err = float(self._rng.normal(0.0, self.noise.rotation_deg)) if self.noise.rotation_deg else 0.0
        p, t = self._pose, self._true
        self._pose = Pose(p.x, p.y, (p.yaw + float(deg)) % 360.0)
        self._true = Pose(t.x, t.y, (t.yaw + float(deg) + err) % 360.0)
        self.odometry.steps += 1
        self.odometry.rotations += 1
        self.odometry.trajectory.append((t.x, t.y, self._true.yaw))

    def forward(self, m: float) -> float:
        """Move ``m`` metres along the heading in small steps; stop before the first contact (a bump). Returns the
        distance the odometry measured (the true one divided by the actuation's error factor)."""
        gain = 1.0 + (float(self._rng.normal(0.0, self.noise.forward_frac)) if self.noise.forward_frac else 0.0)
        gain = max(gain, 0.1)
        t = self._true
        heading = math.radians(t.yaw)
        ux, uy = math.cos(heading), math.sin(heading)
        moved, goal = 0.0, float(m) * gain
        bumped = False
        while moved < goal - 1e-9:
            step = min(self.collision_step, goal - moved)
            nx, ny = t.x + ux * (moved + step), t.y + uy * (moved + step)
            if self.collides(nx, ny):
                bumped = True
                break
            moved += step
        self._true = Pose(t.x + ux * moved, t.y + uy * moved, t.yaw)
        measured = moved / gain
        p, yaw = self._pose, math.radians(self._pose.yaw)
        self._pose = Pose(p.x + math.cos(yaw) * measured, p.y + math.sin(yaw) * measured, p.yaw)
        o = self.odometry
        o.steps += 1
        o.forwards += 1
        o.collisions += int(bumped)
        o.path_length += moved
        o.trajectory.append((self._true.x, self._true.y, t.yaw))
        return measured

    # --- simulation only -----------------------------------------------------------------------
    def true_pose(self) -> Pose:
        """Where the robot really is (simulation only: scoring; the navigator sees ``pose()``)."""
        return self._true

    def collides(self, x: float, y: float) -> bool:
        return self.engine.collides(x, y, self.radius)

    def truth(self) -> np.ndarray:
        """The ground-truth labels of the last captured frame (simulation only: scoring, oracle)."""
        if self._truth is None:
            raise RuntimeError("SimRobot.truth: no frame captured yet")
        return self._truth


def check_start(world: World, start: Pose, radius: float) -> None:
    """Refuse a start pose outside the house or overlapping a wall or a piece of furniture (ConfigError)."""
    if world.region_of(start.x, start.y) is None:
        raise ConfigError(f"nav: start pose ({start.x:.2f}, {start.y:.2f}) is outside the house "
                          f"(bounds {world.bounds}); pick a point in the corridor or a room")
    for box in world.boxes:
        if box.solid and circle_hits(start.x, start.y, radius, box.footprint):
            what = f"a {box.cls}" if box.piece >= 0 else "a wall"
            raise ConfigError(f"nav: start pose ({start.x:.2f}, {start.y:.2f}) puts the robot (radius {radius} m) "
                              f"inside {what} at {box.footprint}; choose another start (or start=corridor|room)")
