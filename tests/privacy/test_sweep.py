"""`python -m ulrzoo -m +sweep=privacy`: the sweep file's jobs and the privacy steps after them (the steps'
subprocesses are replaced by a recorder here; the commands themselves are tested in the other files)."""

from pathlib import Path
from types import SimpleNamespace

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ulrzoo.config.validation import CONF_DIR
from ulrzoo.train import sweeper

sw_ns = SimpleNamespace()


def _sweeper():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+sweep=privacy"], return_hydra_config=True)
    node = OmegaConf.to_container(cfg.hydra.sweeper, resolve=True)
    assert node.pop("_target_") == "hydra_plugins.ulrzoo_plugins.ZooSweeper"   # the zoo sweeper, with privacy steps
    # Not instantiated: Hydra's plugin scan re-imports BasicSweeper, which breaks a second construction in one
    # process; run_privacy only reads .privacy.
    sw_ns.entries, sw_ns.privacy = node["entries"], node["privacy"]
    sw_ns.run_privacy = lambda *a: sweeper.ZooSweeper.run_privacy(sw_ns, *a)
    return cfg, sw_ns


def test_the_privacy_sweep_runs_the_resolution_entries_then_attacks_and_evaluation(tmp_path):
    cfg, sw = _sweeper()
    assert cfg.sweep.name == "privacy" and sw.entries == ["ours-8", "ours", "ours-32"]
    cmds = sweeper.privacy_commands(sw.privacy, [Path("r8"), Path("r16")], tmp_path)
    assert [c[2:7] for c in cmds[:3]] == [["ulrzoo", "attack", "train", "data=privacy_synthetic", f"lr_size={n}"]
                                          for n in (8, 16, 32)]
    assert cmds[3][2:] == ["ulrzoo", "privacy", "data=privacy_synthetic", "evaluator=ocr,face,face_id", "ckpt=r8", "ckpt=r16",
                           *(f"attack={tmp_path / f'attack-lr{n}'}" for n in (8, 16, 32)), f"out={tmp_path / 'privacy'}"]


def test_privacy_steps_reuse_attackers_and_fail_clearly(tmp_path, monkeypatch):
    _, sw = _sweeper()
    (tmp_path / "attack-lr16").mkdir()
    (tmp_path / "attack-lr16" / "weights.pt").write_bytes(b"x")
    calls = []
    monkeypatch.setattr(sweeper.subprocess, "call", lambda cmd: calls.append(cmd[2:]) or 0)
    sw.run_privacy([Path("r8")], tmp_path)
    assert [c[1] for c in calls] == ["attack", "attack", "privacy"]   # python -m ulrzoo attack | privacy
    assert "lr_size=16" not in sum(calls, [])
    monkeypatch.setattr(sweeper.subprocess, "call", lambda cmd: 1)
    with pytest.raises(sweeper.PrivacyStepError, match="privacy sweep step failed: ulrzoo attack"):
        sw.run_privacy([Path("r8")], tmp_path)
