"""`python -m ulrzoo -m +sweep=nav`: the four Table 9 methods trained on simworld, then the 40-trial protocol
(the step's subprocess is replaced by a recorder here; the protocol itself is tested in test_nav_config)."""

from pathlib import Path
from types import SimpleNamespace

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ulrzoo.config.validation import CONF_DIR
from ulrzoo.train import sweeper


def _sweep():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+sweep=nav"], return_hydra_config=True)
    node = OmegaConf.to_container(cfg.hydra.sweeper, resolve=True)
    # Not instantiated (Hydra's plugin scan breaks a second BasicSweeper in one process): run_nav reads .nav only.
    ns = SimpleNamespace(entries=node["entries"], nav=node["nav"], params=node["params"])
    ns.run_nav = lambda *a: sweeper.ZooSweeper.run_nav(ns, *a)
    return cfg, ns


def test_the_nav_sweep_trains_on_simworld_then_navigates_every_model_and_the_oracle(tmp_path, monkeypatch):
    cfg, sw = _sweep()
    assert cfg.sweep.name == "nav" and sw.params == {"data": "simworld", "scale": "nav"}
    assert sweeper.expand_jobs(sw.entries, [f"{k}={v}" for k, v in sw.params.items()])[0][-2:] == ["data=simworld",
                                                                                                  "scale=nav"]
    calls = []
    monkeypatch.setattr(sweeper.subprocess, "call", lambda cmd: calls.append(cmd[2:]) or 0)
    sw.run_nav([Path("runs/fjl"), Path("runs/ours")], tmp_path)
    assert calls == [["ulrzoo", "nav", "evaluate", "ckpt=runs/fjl", "ckpt=runs/ours", "ckpt=oracle", f"out={tmp_path / 'nav'}",
                      "model.backend=onnx", "protocol.houses=5"]]
    monkeypatch.setattr(sweeper.subprocess, "call", lambda cmd: 1)
    with pytest.raises(sweeper.NavStepError, match="nav sweep step failed: ulrzoo nav evaluate"):
        sw.run_nav([Path("runs/fjl")], tmp_path)
