"""The navigation settings: the Hydra config group conf/nav, composed and checked; the commands' help lists them;
`ulrzoo nav evaluate` runs the protocol with its status messages through logging."""

from __future__ import annotations

import json
import logging
import runpy
import sys

import pytest
from omegaconf import OmegaConf

from ulrzoo.cli.nav import main
from ulrzoo.config.compose import CONF_DIR
from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.config import NAV_CONFIG, load_nav_config

TINY = ["world.rooms=[1,1]", "world.extra_furniture=[1,2]", "protocol.world_seed=2", "render.oracle_size=48"]


def test_the_settings_are_the_nav_group_of_the_package_tree_composed_with_hydra():
    assert NAV_CONFIG == CONF_DIR / "nav" / "default.yaml"
    cfg = load_nav_config()
    assert list(cfg) == ["engine", "algorithm", "robot", "world", "noise", "model", "render", "protocol", "paths"]
    assert cfg.engine._target_ == "ulrzoo.nav.mujoco_engine.MujocoEngine" and OmegaConf.is_struct(cfg)
    # the documented command lines (docs/NAV.md), in Hydra's grammar
    cfg = load_nav_config(["algorithm.max_steps=300", "protocol.repeats=1", "render.size=32", "robot.radius=0.25",
                           "world.rooms=[1,2]", "protocol.targets=[chair,sofa]", "++algorithm.max_bumps=2"])
    assert (cfg.algorithm.max_steps, cfg.protocol.repeats, cfg.render.size, cfg.robot.radius) == (300, 1, 32, 0.25)
    assert list(cfg.world.rooms) == [1, 2] and list(cfg.protocol.targets) == ["chair", "sofa"]
    assert cfg.algorithm.max_bumps == 2


def test_unknown_keys_are_refused_naming_the_nearest():
    with pytest.raises(ConfigError, match=r"algorithm.max_step=3: algorithm.max_step is not a navigation setting; "
                                          r"nearest: algorithm.max_steps") as err:
        load_nav_config(["algorithm.max_step=3", "robot.radus=1"])
    assert "robot.radus is not a navigation setting; nearest: robot.radius" in str(err.value)   # both named
    with pytest.raises(ConfigError, match=r"\+world.door=1: world.door is not a navigation setting; nearest: world.door_width"):
        load_nav_config(["+world.door=1"])
    with pytest.raises(ConfigError, match="is a setting already: set it without the"):
        load_nav_config(["+algorithm.max_steps=3"])
    with pytest.raises(ConfigError, match="cannot be removed"):
        load_nav_config(["~render.size"])
    with pytest.raises(ConfigError, match="does not parse"):
        load_nav_config(["world.rooms=[1,"])


def test_bad_values_give_one_config_error_listing_each():
    with pytest.raises(ConfigError, match="2 invalid settings") as err:
        load_nav_config(["algorithm.max_steps=many", "world.rooms=[3,1]"])
    assert "algorithm.max_steps=many: must be an integer >= 1" in str(err.value)
    assert "world.rooms=[3,1]: must be [min, max] with min <= max" in str(err.value)
    for bad, words in [("protocol.starts=[kitchen]", "start kinds"), ("render.size=8", "an integer >= 16 or null"),
                       ("robot.fovy_deg=0", "a number in (0.0, 180.0)"), ("engine=mujoco", "a node with a _target_"),
                       ("engine._target_=no_such_module.Engine", "cannot be imported")]:
        with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")):
            load_nav_config([bad])


def test_help_lists_every_setting_with_its_default_and_comment(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "ulrzoo nav" in out and "ckpt=" in out
    assert "algorithm.max_steps=300" in out and "the step budget" in out
    assert "engine._target_=ulrzoo.nav.mujoco_engine.MujocoEngine" in out and "world.rooms=[2,4]" in out
    assert main(["evaluate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "ulrzoo nav evaluate" in out and "protocol.repeats=5" in out


def test_nav_evaluate_runs_the_protocol_and_logs_each_trial(tmp_path, capsys, caplog):
    assert main(["evaluate"]) == 2 and "give at least one ckpt=" in capsys.readouterr().err
    assert main(["evaluate", "ckpt=oracle", "protocol.repats=1"]) == 2
    assert "nearest: protocol.repeats" in capsys.readouterr().err
    caplog.set_level(logging.INFO, logger="ulrzoo")
    args = ["evaluate", "ckpt=oracle", f"out={tmp_path}", *TINY, "protocol.targets=[table]", "protocol.starts=[room]",
            "protocol.repeats=1"]
    assert main(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("oracle: success 1.000") and out[-1] == f"results: {tmp_path / 'oracle' / 'results.json'}"
    [trial] = [r for r in caplog.records if r.name == "ulrzoo.nav.protocol"]
    assert trial.levelno == logging.INFO and trial.getMessage().startswith("oracle: table from room (house 0, repeat 0): success")
    results = json.loads((tmp_path / "oracle" / "results.json").read_text())
    assert results["nav"]["engine"] == {"_target_": "ulrzoo.nav.mujoco_engine.MujocoEngine"}
    assert results["summary"]["trials"] == 1


def test_python_m_ulrzoo_nav_is_the_nav_subcommand(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["python -m ulrzoo.nav", "evaluate", "--help"])
    with pytest.raises(SystemExit) as done:
        runpy.run_module("ulrzoo.nav", run_name="__main__")
    out = capsys.readouterr().out
    assert done.value.code == 0 and "ulrzoo nav evaluate" in out and "protocol.world_seed=0" in out
