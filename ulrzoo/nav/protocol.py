"""``ulrzoo nav evaluate ckpt=A [ckpt=B ...] [out=DIR] [device=cpu] [overrides]``

The paper's navigation protocol for each model: 4 targets x 2 starts x 5 repeats = 40 trials (conf/nav
``protocol``), each repeat a seeded perturbation of the furniture layout and the start pose. Per model it
writes ``<out>/<name>-<sha8>/episodes/<target>-<start>-seed<r>.json`` (``<sha8>``: the model file's sha256, so
two models never share a folder) and ``<out>/<name>-<sha8>/results.json``: success rate, SPL, mean steps,
temporal consistency, time per episode split into render / model / planning, per target and per start.
An episode file there already is reused (a killed evaluation resumes) only when its key (episode.episode_key:
the model file, the settings that change an episode, the trial) is this one's; a torn file, or one made under
another key, is run again and replaced. ``ckpt=oracle`` (folder ``oracle``) scores the ground-truth segmentation
(the algorithm's ceiling).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from ulrzoo import __version__
from ulrzoo.core.io import atomic_write_json, folder_lock
from ulrzoo.metrics.stats import wilson_interval
from ulrzoo.nav.episode import episode_key, read_episode, run_episode
from ulrzoo.nav.segmenter import load_segmenter

log = logging.getLogger(__name__)


def _mean(values) -> float | None:
    values = [float(v) for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The protocol's numbers over episode records."""
    def block(eps):
        wins = sum(bool(e["success"]) for e in eps)
        return {"trials": len(eps), "success": _mean(e["success"] for e in eps),
                "success_ci95": list(wilson_interval(wins, len(eps))) if eps else None,   # 40 trials: about +-.15
                "spl": _mean(e["spl"] for e in eps)}

    def rate(key):
        return _mean(e.get(key) for e in episodes)

    seconds = {k: _mean(e["seconds"][k] for e in episodes) for k in ("render", "model", "planning", "setup")}
    seconds["episode"] = float(sum(v for v in seconds.values() if v is not None))   # what the robot's episode costs
    seconds["scoring"] = _mean(e["seconds"].get("scoring") for e in episodes)        # SPL's viewpoints (evaluation only)
    return {
        **block(episodes),
        "claimed_found": _mean(e["claimed_found"] for e in episodes),
        "soft_spl": rate("soft_spl"),
        "final_distance_m": rate("final_distance_m"),
        "success_1m": rate("success_1m"),
        "success_1m_ci95": (list(wilson_interval(sum(bool(e.get("success_1m")) for e in episodes), len(episodes)))
                            if episodes else None),
        "feasible_trials": sum(e.get("success_viewpoints", 0) > 0 for e in episodes),
        # stricter than the paper's rule: the robot also stopped there because its model said "found"
        "success_and_claimed": _mean(e["success"] and e["claimed_found"] for e in episodes),
        "mean_steps": _mean(e["steps"] for e in episodes),
        "mean_path_length_m": _mean(e["path_length_m"] for e in episodes),
        "mean_collisions": _mean(e["collisions"] for e in episodes),
        "temporal_consistency": _mean(e["temporal_consistency"] for e in episodes),
        "frames_per_episode": _mean(e["frames_segmented"] for e in episodes),
        "seconds_per_episode": seconds,
        "ms_per_frame": 1000 * (_mean(e["seconds"]["per_frame"] for e in episodes) or 0.0),
        "backend": ", ".join(sorted({str(e["seconds"].get("backend", "eager")) for e in episodes})),   # which ran the model
        "stop_reasons": {r: sum(e["stop_reason"] == r for e in episodes) for r in sorted({e["stop_reason"] for e in episodes})},
        "by_target": {t: block([e for e in episodes if e["target"] == t]) for t in sorted({e["target"] for e in episodes})},
        "by_start": {s: block([e for e in episodes if e["start"] == s]) for s in sorted({e["start"] for e in episodes})},
        "by_house": {str(h): block([e for e in episodes if e.get("house", 0) == h])
                     for h in sorted({e.get("house", 0) for e in episodes})},
    }


def model_name(ckpt: str, model) -> str:
    """The zoo entry a model is (its weights' run identity, else the run folder's results.json: a stage run,
    e.g. PP-384, keeps its weights in the stage cache), else ``<pipeline>-<seg>``."""
    zoo = model.run.get("zoo")
    results = Path(ckpt) / "results.json"
    if not zoo and results.is_file():
        try:
            zoo = (json.loads(results.read_text()).get("run") or {}).get("zoo")
        except (OSError, ValueError):
            zoo = None
    return str(zoo or f"{model.pipeline}-{model.seg_name}")


def model_folder(name: str, segmenter) -> str:
    """The folder of one model's evaluation: ``<name>-<first 8 of its file's sha256>`` (two runs whose folders share
    a last name, or two seeds of one zoo entry, stay apart), ``oracle`` for the ground truth."""
    sha = getattr(segmenter, "sha256", None)
    return f"{name}-{sha[:8]}" if sha else str(name)


def planned_trials(cfg) -> int:
    p = cfg.protocol
    return len(p.targets) * len(p.starts) * int(p.repeats) * int(p.houses)


def episode_file(house: int, target: str, start: str, repeat: int) -> str:
    """``<target>-<start>-seed<r>.json`` in the protocol's house, ``house<h>/...`` in house h > 0."""
    name = f"{target}-{start}-seed{repeat}.json"
    return name if house == 0 else f"house{house}/{name}"


def evaluate_model(ckpt: str, cfg, out: Path, device: str = "cpu", segmenter=None) -> Path:
    """The 40 trials of one model (or the oracle) -> results.json; returns its path. Each finished trial is a
    status message (logging, INFO); a trial whose episode file is there already, made under the same key, is
    reused. ``segmenter``: the loaded model of ``ckpt`` (the command loads every model before the first trial)."""
    if segmenter is None:
        segmenter = load_segmenter(ckpt, device, int(cfg.render.oracle_size), str(cfg.model.backend), str(cfg.model.precision))
    model = None if ckpt == "oracle" else segmenter.loaded
    name = "oracle" if model is None else model_name(ckpt, model)
    folder = out / model_folder(name, segmenter)
    folder.mkdir(parents=True, exist_ok=True)
    # a second evaluation of this model into the same out= waits, then reuses what the first ran under its key
    with folder_lock(folder, "navigation evaluation"):
        episodes, reused = [], 0
        t0 = time.perf_counter()
        for house in range(int(cfg.protocol.houses)):
            for target in cfg.protocol.targets:
                for start in cfg.protocol.starts:
                    for r in range(int(cfg.protocol.repeats)):
                        path = folder / "episodes" / episode_file(house, str(target), str(start), r)
                        key = episode_key(cfg, segmenter, str(target), str(start), r, house)
                        old, why = read_episode(path, key)
                        if old is not None:
                            episodes.append(old)
                            reused += 1
                            log.debug("%s: %s from %s (house %d, repeat %d): reusing %s", name, target, start, house, r, path)
                            continue
                        if why:
                            log.warning("%s: running %s again: %s", name, path, why)
                        record = run_episode(segmenter, cfg, str(target), str(start), r, house=house).record
                        atomic_write_json(path, record)
                        episodes.append(record)
                        log.info("%s: %s from %s (house %d, repeat %d): %s (%s, %d steps)", name, target, start, house,
                                 r, "success" if record["success"] else "failure", record["stop_reason"], record["steps"])
        results = {
            "nav": {"ckpt": str(ckpt), "name": name, "zoo": None if model is None else name,
                    "model_sha256": getattr(segmenter, "sha256", None),
                    "run": {} if model is None else dict(model.run), "privacy": bool(segmenter.privacy),
                    "render_size": int(cfg.render.size or segmenter.size),
                    **{k: OmegaConf.to_container(cfg[k], resolve=True)
                       for k in ("protocol", "algorithm", "robot", "world", "engine", "noise", "model")},
                    "trials": {"planned": planned_trials(cfg), "ran": len(episodes) - reused, "reused": reused},
                    "ulrzoo_version": __version__},
            "summary": summarize(episodes),
            # one line per trial, for paired tests between models on the same trials (report: McNemar)
            "trials": [{"house": int(e.get("house", 0)), "target": e["target"], "start": e["start"], "seed": e["seed"],
                        "success": bool(e["success"])} for e in episodes],
            "wall_seconds": round(time.perf_counter() - t0, 2),
        }
        return atomic_write_json(folder / "results.json", results)
