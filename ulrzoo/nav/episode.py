"""One navigation episode: world + start -> Algorithm 1 -> episode.json, a top-down map, a frame strip.

Success is judged as the paper does, on the final frame: the target's pixels cover at least the stop
fraction (40%) of it. It is scored on the ground-truth labels of that frame; the segmenter's own claim
(its prediction's coverage, and whether the algorithm said "found") is recorded beside it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf
from PIL import Image

from ulrzoo.config.validation import shown, unwritable_on_trial
from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write, atomic_write_json
from ulrzoo.data.classes import CLASS_INDEX, CLASS_NAMES, PALETTE, colorize
from ulrzoo.nav.algorithm import Navigator, Outcome, class_fraction
from ulrzoo.nav.config import EPISODE_SETTINGS
from ulrzoo.nav.engine import Pose, make_engine
from ulrzoo.nav.feasibility import feasible_world
from ulrzoo.nav.robot import ActuationNoise, SimRobot, check_start, circle_hits
from ulrzoo.nav.scoring import (
    distance_to_instances,
    shortest_path,
    soft_spl,
    spl,
    success_viewpoints,
    temporal_consistency,
)
from ulrzoo.nav.world import TARGET_CLASSES, World

STARTS = ("corridor", "room")
# A fixed start stands in open floor, as an experimenter would place the robot: this much clear of walls and
# furniture besides its radius (ours). At 0.05 m the room start of a room with a table in its middle touched the
# table, which the camera then saw edge-on.
START_CLEARANCE_M = 0.5


@dataclass
class Episode:
    world: World
    start: Pose
    target: str
    outcome: Outcome
    record: dict[str, Any]


def start_pose(world: World, start: str, target: str, radius: float) -> Pose:
    """The protocol's fixed starts (the paper's: one in the corridor, one inside the room): ``corridor`` near
    the corridor's x = 0 end (0.6 m in), facing along it; ``room`` near the middle of the room that holds the
    first instance of ``target`` (each target's own room), facing away from its door. Each is the free point
    nearest there with ``START_CLEARANCE_M`` of open floor round the robot. ``X,Y,YAW`` gives one explicitly
    (checked: never inside a wall or furniture). A house without the target starts ``room`` in its first room."""
    if start not in STARTS:
        try:
            x, y, yaw = (float(v) for v in start.split(","))
        except ValueError:
            raise ConfigError(f"nav: start={start!r}; use corridor, room or X,Y,YAW (metres, degrees)") from None
        pose = Pose(x, y, yaw % 360)
        check_start(world, pose, radius)
        return pose
    obstacles = world.obstacles()
    if start == "corridor":
        c = world.corridor
        centre, yaw = (c.x0 + 0.6, (c.y0 + c.y1) / 2), 0.0
    else:
        rooms = [p.room for p in world.pieces if p.cls == target and p.room >= 0]
        i = rooms[0] if rooms else 0
        centre, yaw = world.rooms[i].centre, 90.0 if world.room_side[i] > 0 else 270.0
    ring = sorted(((dx, dy) for dx in np.arange(-2.0, 2.01, 0.1) for dy in np.arange(-2.0, 2.01, 0.1)),
                  key=lambda d: (round(float(np.hypot(*d)), 6), d))
    for dx, dy in ring:
        x, y = float(centre[0] + dx), float(centre[1] + dy)
        if world.region_of(x, y) is not None and not any(circle_hits(x, y, radius + START_CLEARANCE_M, o) for o in obstacles):
            return Pose(x, y, yaw)
    raise RuntimeError(f"nav: no free {start} start within 2 m of {centre} in plan {world.plan_seed}")


def trial_noise(cfg, segmenter, target: str, start: str, seed: int, house: int) -> ActuationNoise:
    """The actuation noise of one trial (conf/nav ``noise``), drawn from (house, target, start, repeat): the same
    trial is the same episode, another repeat another trajectory in the same house. Off for the oracle unless
    ``noise.oracle`` (its row is the algorithm alone)."""
    n = cfg.noise
    if segmenter.name == "oracle" and not bool(n.oracle):
        return ActuationNoise()
    words = [int(house), int(seed), *(ord(ch) for ch in f"{target}/{start}")]
    draw = int(np.random.SeedSequence(words).generate_state(1)[0])
    return ActuationNoise(float(n.rotation_deg), float(n.forward_frac), draw)


def _leaves(value, prefix: str) -> dict[str, Any]:
    """A config node as dotted leaf keys (``algorithm.max_steps``: 300), so that two keys can be compared key by key."""
    if isinstance(value, DictConfig | ListConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_leaves(v, f"{prefix}.{k}"))
        return out
    return {prefix: value}


def episode_key(cfg, segmenter, target: str, start: str, seed: int, house: int = 0) -> dict[str, Any]:
    """What makes an episode what it is: the model file (its sha256; ``oracle`` for the ground truth), the settings
    that change an episode (EPISODE_SETTINGS, and the render size they give this model) and the trial. Recorded in
    every episode file; an episode is reused only under an equal key (JSON-normalised, so a file's key compares
    equal to a fresh one)."""
    settings: dict[str, Any] = {}
    for k in EPISODE_SETTINGS:
        settings.update(_leaves(OmegaConf.select(cfg, k), k))
    key = {"model": getattr(segmenter, "sha256", None) or str(segmenter.name),
           "render_size": int(cfg.render.size or segmenter.size), "settings": dict(sorted(settings.items())),
           "trial": {"target": str(target), "start": str(start), "seed": int(seed), "house": int(house)}}
    return json.loads(json.dumps(key))


def key_difference(made, asked: dict[str, Any]) -> str:
    """Why an episode made under key ``made`` is not the episode ``asked`` for, in words ('' when it is)."""
    if not isinstance(made, dict):
        return "it records no key (made by an older ulrzoo, or not by ulrzoo nav)"
    if made == asked:
        return ""
    why = []
    if made.get("model") != asked["model"]:
        why.append(f"another model ({str(made.get('model'))[:12]}, not {asked['model'][:12]})")
    if made.get("trial") != asked["trial"]:
        why.append(f"another trial ({made.get('trial')})")
    if made.get("render_size") != asked["render_size"]:
        why.append(f"render size {made.get('render_size')} (now {asked['render_size']})")
    old = made.get("settings") if isinstance(made.get("settings"), dict) else {}
    new = asked["settings"]
    changed = [k for k in sorted(set(old) | set(new)) if old.get(k, "<unset>") != new.get(k, "<unset>")]
    if changed:
        listed = ", ".join(f"{k}={shown(old.get(k, '<unset>'), compact=True)} (now "
                           f"{shown(new.get(k, '<unset>'), compact=True)})" for k in changed[:3])
        why.append("other settings: " + listed + (f" and {len(changed) - 3} more" if len(changed) > 3 else ""))
    return "; ".join(why) or "another key"


def read_episode(path: Path, key: dict[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """(the episode record at ``path`` if it was made under ``key``, else None; why not, '' when there is no file).
    A torn or unreadable file is no episode: the caller runs it again and replaces it."""
    if not path.is_file():
        return None, ""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:   # ValueError: JSONDecodeError and UnicodeDecodeError
        return None, f"it is unreadable ({type(err).__name__}: {str(err).splitlines()[0][:80]}), torn by a kill?"
    if not isinstance(record, dict):
        return None, "it is not an episode record (a JSON object)"
    why = key_difference(record.get("key"), key)
    return (None, f"it is another episode: {why}") if why else (record, "")


def check_out(folder: Path, setting: str = "out") -> Path:
    """``folder`` can be created and written (probed with a throw-away file in its nearest existing folder), or one
    ConfigError naming it: before any episode runs, not after."""
    folder = Path(folder)
    why = unwritable_on_trial(folder)
    if why:
        raise ConfigError(f"nav: cannot write to {folder.absolute()} ({setting}=): {why}; choose another {setting}= "
                          "or make it writable")
    return folder


def run_episode(segmenter, cfg, target: str, start: str = "corridor", seed: int = 0,
                world: World | None = None, house: int = 0) -> Episode:
    """One episode of ``target`` from ``start``, repeat ``seed``, in house ``house`` (plan seed
    ``protocol.world_seed + house``, made feasible: :mod:`ulrzoo.nav.feasibility`). Repeats are real
    repetitions: the house and the start are the same, the actuation noise (conf/nav ``noise``) is drawn anew.
    ``world``: a house of the caller's instead (not checked for feasibility)."""
    if target not in CLASS_INDEX or target in ("background",):
        raise ConfigError(f"nav: unknown target class {target!r}; choose one of {list(TARGET_CLASSES)} "
                          f"(or another of {list(CLASS_NAMES[1:])})")
    rc = cfg.robot
    t0 = time.perf_counter()
    goals = None
    if world is None:
        feasible = feasible_world(cfg, plan_seed=int(cfg.protocol.world_seed) + int(house))
        world, goals = feasible.world, feasible.viewpoints.get(target)
    setup_world_s = time.perf_counter() - t0   # checked once per house and process: the evaluation's cost
    pose = start_pose(world, start, target, float(rc.radius))
    t0 = time.perf_counter()
    engine = make_engine(cfg, world)
    size = int(cfg.render.size or segmenter.size)

    def degrade(rgb: np.ndarray) -> np.ndarray:   # the model's own degradation: HR view -> its ULR frame
        return segmenter.preprocess(rgb)[0]

    noise = trial_noise(cfg, segmenter, target, start, seed, house)
    robot = SimRobot(engine, pose, size, degrade, privacy=segmenter.privacy, radius=float(rc.radius),
                     collision_step=float(rc.collision_step_m), noise=noise)
    navigator = Navigator(robot, segmenter, target, cfg.algorithm, float(rc.camera_height),
                          float(rc.camera_pitch_deg), float(rc.fovy_deg))
    build_s = time.perf_counter() - t0
    outcome = navigator.run()
    t1 = time.perf_counter()   # scoring (the success viewpoints of SPL) is the evaluation's cost, not the robot's
    if goals is None:
        goals = success_viewpoints(engine, target, float(rc.radius), float(cfg.algorithm.stop_fraction))
    engine.close()
    last = outcome.looks[-1]
    tid = list(segmenter.class_names).index(target)
    truth_cover = class_fraction(last.truth, CLASS_INDEX[target])
    success = truth_cover >= float(cfg.algorithm.stop_fraction)
    radius = float(rc.radius)
    end = robot.true_pose()
    shortest = shortest_path(world, (pose.x, pose.y), goals, radius)
    final = 0.0 if success else shortest_path(world, (end.x, end.y), goals, radius)
    to_object = distance_to_instances(world, (end.x, end.y), target, radius)
    scoring_s = time.perf_counter() - t1 + setup_world_s
    o = robot.odometry
    n = len(outcome.looks)
    model_s = sum(lk.model_seconds for lk in outcome.looks)
    tc = temporal_consistency([lk.pred for lk in outcome.looks], [lk.truth for lk in outcome.looks])
    record = {
        "key": episode_key(cfg, segmenter, target, start, seed, house),
        "target": target, "start": start, "seed": int(seed), "house": int(house), "segmenter": segmenter.name,
        "world": {"plan_seed": world.plan_seed, "layout_seed": world.layout_seed, "rooms": len(world.rooms),
                  "pieces": [p.cls for p in world.pieces]},
        "start_pose": [pose.x, pose.y, pose.yaw],
        "success": bool(success), "claimed_found": bool(outcome.found), "stop_reason": outcome.reason,
        "final_target_fraction": {"truth": truth_cover, "claimed": class_fraction(last.pred, tid)},
        "steps": o.steps, "rotations": o.rotations, "forward_moves": o.forwards, "collisions": o.collisions,
        "path_length_m": o.path_length, "shortest_path_m": shortest,
        "success_viewpoints": len(goals),
        "spl": spl(success, shortest, o.path_length),
        "soft_spl": soft_spl(shortest, final, o.path_length),
        "final_distance_m": final,              # geodesic, from where it stopped to the nearest success viewpoint
        "distance_to_target_m": to_object,      # from its centre to the nearest instance's surface (geodesic)
        "success_1m": bool(outcome.found and to_object is not None and to_object <= 1.0),   # Habitat's ObjectNav rule
        "noise": {"rotation_deg": noise.rotation_deg, "forward_frac": noise.forward_frac, "seed": noise.seed},
        "odometry_drift_m": math.dist((end.x, end.y), (robot.pose().x, robot.pose().y)),
        "frames_segmented": n, "temporal_consistency": tc,
        "seconds": {"render": robot.render_seconds, "model": model_s, "planning": outcome.planning_seconds,
                    "setup": build_s, "scoring": scoring_s, "per_frame": (robot.render_seconds + model_s) / max(n, 1),
                    "backend": getattr(segmenter, "backend", "eager")},   # what ran the model: eager, onnx fp32, ...
        "render_size": size, "privacy": bool(segmenter.privacy),
        "trajectory": [list(p) for p in o.trajectory], "waypoints": [list(w) for w in outcome.waypoints],
    }
    return Episode(world, pose, target, outcome, record)


# ---------------------------------------------------------------------------------------------- figures
def draw_map(episode: Episode, path: str | Path) -> Path:
    """Top-down map: walls, furniture by class colour (the target outlined), trajectory, waypoints, start."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    world = episode.world
    b = world.bounds
    fig, ax = plt.subplots(figsize=(max(4, (b.x1 - b.x0) * 0.9), max(3, (b.y1 - b.y0) * 0.9)), dpi=100)
    for box in world.boxes:
        if box.cls in ("ceiling",):
            continue
        fp = box.footprint
        colour = PALETTE[CLASS_INDEX[box.cls]] / 255.0
        is_target = box.cls == episode.target
        ax.add_patch(Rectangle((fp.x0, fp.y0), fp.x1 - fp.x0, fp.y1 - fp.y0, facecolor=colour,
                               edgecolor="red" if is_target else "none", linewidth=2 if is_target else 0, zorder=2))
    traj = np.array(episode.record["trajectory"])
    ax.plot(traj[:, 0], traj[:, 1], "-", color="black", linewidth=1.5, zorder=3, label="trajectory")
    for x, y, yaw in traj[-1:]:
        ax.arrow(x, y, 0.3 * math.cos(math.radians(yaw)), 0.3 * math.sin(math.radians(yaw)), width=0.03, color="black", zorder=4)
    if episode.record["waypoints"]:
        wp = np.array(episode.record["waypoints"])
        ax.plot(wp[:, 0], wp[:, 1], "x", color="blue", markersize=7, zorder=4, label="waypoints")
    ax.plot([episode.start.x], [episode.start.y], "o", color="green", markersize=8, zorder=4, label="start")
    handles = [Rectangle((0, 0), 1, 1, facecolor=PALETTE[CLASS_INDEX[c]] / 255.0) for c in ("wall", *TARGET_CLASSES)]
    ax.legend(handles + ax.get_legend_handles_labels()[0], ["wall", *TARGET_CLASSES] + ax.get_legend_handles_labels()[1],
              loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)
    r = episode.record
    ax.set_title(f"{r['segmenter']}: {r['target']} from {r['start']} (seed {r['seed']}): "
                 f"{'success' if r['success'] else 'failure'}, {r['stop_reason']}, {r['steps']} steps", fontsize=8)
    ax.set_xlim(b.x0 - 0.3, b.x1 + 0.3)
    ax.set_ylim(b.y0 - 0.3, b.y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    out = atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return out


def frame_strip(episode: Episode, max_frames: int = 16) -> np.ndarray:
    """Columns of evenly chosen frames: the 16x16 input (nearest-upsampled), the SR output, the segmentation."""
    looks = episode.outcome.looks
    idx = np.unique(np.linspace(0, len(looks) - 1, min(max_frames, len(looks))).round().astype(int))
    cols = []
    for i in idx:
        lk = looks[i]
        s = lk.pred.shape[0]
        lr = lk.lr if lk.lr is not None else np.zeros((16, 16, 3), np.uint8)
        up = np.asarray(Image.fromarray(lr).resize((s, s), Image.NEAREST))
        sr = lk.sr if lk.sr is not None else colorize(lk.truth)   # the oracle: its "segmenter input" is the truth
        cols.append(np.concatenate([up, sr, colorize(lk.pred)], axis=0))
        cols.append(np.full((3 * s, 2, 3), 255, np.uint8))
    return np.concatenate(cols[:-1], axis=1)


def write_episode(episode: Episode, out: str | Path) -> Path:
    """episode.json, map.png and frames.png into ``out``; returns the episode.json path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    draw_map(episode, out / "map.png")
    strip = Image.fromarray(frame_strip(episode))
    atomic_write(out / "frames.png", lambda f: strip.save(f, format="PNG"))
    return atomic_write_json(out / "episode.json", episode.record)
