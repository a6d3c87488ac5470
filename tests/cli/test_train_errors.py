"""`ulrzoo train` ends a config error in one line, exit 2, and leaves no run folder behind (issue 26)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ulrzoo.cli import train


def _run(tmp_path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "disabled"}
    env.pop("ULRZOO_OUTPUT", None)
    return subprocess.run([sys.executable, "-m", "ulrzoo", *args, f"paths.output_dir={tmp_path}/out",
                           f"paths.cache_dir={tmp_path}/cache"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args, says", [
    # no +pipeline= / +seg=: Hydra had made outputs/runs/unset-unset/quick-seed0 (.hydra/ and an empty log)
    ((), "config error: missing choice: +pipeline=NAME, +seg=NAME"),   # then the choices, one line each
    (("+pipeline=pp", "+seg=deeplab", "scale.hr=abc"), "config error: scale.hr=abc: must be an integer"),
    # an explicit file that is not there: refused before the hr_seg stage trains (it used to train, then fail)
    (("+pipeline=pp", "+seg=sam", "seg.checkpoint=nowhere/sam.pth"),
     "config error: seg.checkpoint=nowhere/sam.pth: no such file"),
    # an unknown pipeline: Hydra's 15-line report and exit 1 before
    (("+pipeline=bogus", "+seg=deeplab"), "config error: +pipeline=bogus: there is no config 'pipeline/bogus'"),
])
def test_a_config_error_is_one_line_exit_2_and_leaves_no_folder(tmp_path, args, says):
    proc = _run(tmp_path, *args)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines[0].startswith(says) and (len(lines) == 1 or "missing choice" in says), proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()
    assert not (tmp_path / "outputs").exists()


def test_only_a_folder_holding_hydras_files_alone_is_removed(tmp_path, monkeypatch):
    root = tmp_path / "out"
    empty = root / "runs" / "pp-deeplab" / "quick-seed0" / "scale.hr=abc"
    (empty / ".hydra").mkdir(parents=True)
    (empty / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (empty / "train.log").write_text("")
    sibling = root / "runs" / "pp-deeplab" / "quick-seed1"
    (sibling / "checkpoints").mkdir(parents=True)
    (sibling / ".hydra").mkdir()
    monkeypatch.setattr(train, "_ROOT_EXISTED", {root.absolute(): True})
    assert train.remove_unused_run_folder(empty, root)
    assert not (root / "runs" / "pp-deeplab" / "quick-seed0").exists()   # its emptied parent too
    assert sibling.is_dir() and root.is_dir()                              # a run's folder, and the root
    assert not train.remove_unused_run_folder(sibling, root) and (sibling / "checkpoints").is_dir()
    (sibling / "checkpoints").rmdir()
    monkeypatch.setattr(train, "_ROOT_EXISTED", {root.absolute(): False})  # this command made the root
    assert train.remove_unused_run_folder(sibling, root) and not root.exists()
