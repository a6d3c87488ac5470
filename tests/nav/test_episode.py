"""Whole episodes with the oracle in a fixed tiny world (one room): each target is found, an absent one ends
"not found" within the budget; the CLI writes its three outputs; bad input gives one clear error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ulrzoo.cli.nav import main
from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.episode import run_episode
from ulrzoo.nav.segmenter import OracleSegmenter, model_class_names
from ulrzoo.nav.world import build_world

TINY = ["world.rooms=[1,1]", "world.extra_furniture=[1,2]", "protocol.world_seed=2", "render.oracle_size=48"]


@pytest.fixture(scope="module")
def cfg():
    return load_nav_config(TINY)


@pytest.mark.parametrize("target", ["sofa", "chair", "table", "painting"])
def test_the_oracle_finds_each_target_in_the_tiny_world(cfg, target):
    # from the corridor, through the door (from the room's open-floor start the table hides this world's sofa
    # from all the floor the robot sees: the one case docs/NAV.md lists that the exploration does not solve)
    ep = run_episode(OracleSegmenter(48), cfg, target, "corridor", 0)
    r = ep.record
    assert r["success"] and r["claimed_found"] and r["stop_reason"] == "found"
    # success is the paper's rule on the final frame's ground truth, recomputed here from the frame itself
    last = ep.outcome.looks[-1].truth
    assert (last == {"sofa": 9, "chair": 4, "table": 10, "painting": 8}[target]).mean() >= 0.4
    assert r["steps"] <= cfg.algorithm.max_steps and r["frames_segmented"] == len(ep.outcome.looks)
    assert 0 < r["spl"] <= 1 and r["temporal_consistency"] == 1.0


def test_an_absent_target_ends_not_found_within_the_budget(cfg):
    world = build_world(cfg.world, 2, 0)
    assert "bed" not in world.classes_present()
    r = run_episode(OracleSegmenter(48), cfg, "bed", "room", 0, world=world).record
    assert r["stop_reason"] == "not found" and not r["success"]
    assert r["steps"] < cfg.algorithm.max_steps


def test_the_cli_writes_the_map_the_strip_and_episode_json(tmp_path, capsys):
    out = tmp_path / "ep"
    assert main(["ckpt=oracle", "target=sofa", "start=room", "seed=0", f"out={out}", *TINY]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"results: {out / 'episode.json'}"
    record = json.loads((out / "episode.json").read_text())
    for key in ("success", "steps", "path_length_m", "rotations", "frames_segmented", "stop_reason", "seconds"):
        assert key in record
    from PIL import Image
    strip = np.asarray(Image.open(out / "frames.png"))
    assert strip.shape[0] == 3 * 48 and Image.open(out / "map.png").size[0] > 200


def test_bad_input_gives_one_clear_error(cfg, capsys):
    with pytest.raises(ConfigError, match="unknown target class 'unicorn'"):
        run_episode(OracleSegmenter(48), cfg, "unicorn", "room", 0)
    with pytest.raises(ConfigError, match="inside a sofa|inside a wall|outside the house"):
        world = build_world(cfg.world, 2, 0)
        sofa = next(p for p in world.pieces if p.cls == "sofa")
        run_episode(OracleSegmenter(48), cfg, "chair", "{},{},0".format(*sofa.footprint.centre), 0, world=world)
    with pytest.raises(ConfigError, match="without 'floor'"):
        model_class_names({"class_names": ["background", "chair", "table"]}, "m.pt")
    assert model_class_names({"num_classes": 14}, "m.pt")[5] == "floor"
    assert main(["ckpt=oracle", "target=sofa", "algorithm.no_such_key=1"]) == 2
    assert "bad override" in capsys.readouterr().err
