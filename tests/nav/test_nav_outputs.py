"""`ulrzoo nav` and `ulrzoo nav evaluate` keep every model's episodes apart and never reuse one made otherwise
(issue 26: bad 3-5, the navigation weak cases, outputs).

The protocol runs on MuJoCo in a one-room house with one target, one start and one repeat (a few seconds a trial).
The "models" are oracles with a model file each (a few bytes, so each has its own sha256): the tests are about
which episodes belong to which model file, not about a network.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from ulrzoo.cli.nav import main
from ulrzoo.core.io import sha256_file
from ulrzoo.data.classes import CLASS_INDEX
from ulrzoo.nav import episode as episode_module
from ulrzoo.nav import protocol, segmenter
from ulrzoo.nav.segmenter import OracleSegmenter, Segmentation

TINY = ["world.rooms=[1,1]", "world.extra_furniture=[1,2]", "protocol.world_seed=2", "render.oracle_size=32"]
ONE = ["protocol.targets=[table]", "protocol.starts=[room]", "protocol.repeats=1"]   # table from room: found in 16 steps


class FileOracle(OracleSegmenter):
    """A stand-in model: the oracle behind a model file of its own. ``blind``: it never sees the target (its class
    becomes background), so its episodes fail where the oracle's succeed: its numbers differ."""

    def __init__(self, path: Path, blind: bool = False) -> None:
        super().__init__(size=32)
        weights = path / "weights.pt" if path.is_dir() else path
        self.loaded = SimpleNamespace(path=weights, run={"zoo": "ours", "data": "simworld", "scale": "quick"},
                                      pipeline="ours", seg_name="deeplab")
        self.sha256 = sha256_file(weights)
        self.name, self.blind = "ours", blind

    def __call__(self, frame, robot):
        truth = robot.truth().copy()
        if self.blind:
            truth[truth == CLASS_INDEX["table"]] = 0
        return Segmentation(truth, None, 0.0)


@pytest.fixture
def two_runs(tmp_path, monkeypatch):
    """Two run folders that share their last name (quick-seed0/tag, quick-seed1/tag), loaded as FileOracles."""
    runs = []
    for seed in (0, 1):
        run = tmp_path / "runs" / f"quick-seed{seed}" / "tag"
        run.mkdir(parents=True)
        (run / "weights.pt").write_bytes(f"model of seed {seed}".encode())
        runs.append(run)

    def load(ckpt, device="cpu", oracle_size=64, backend="eager", precision="fp32"):
        if ckpt == "oracle":
            return OracleSegmenter(size=oracle_size)
        path = Path(ckpt)
        return FileOracle(path, blind=path.parent.name.endswith("seed1"))

    monkeypatch.setattr(segmenter, "load_segmenter", load)
    monkeypatch.setattr(protocol, "load_segmenter", load, raising=False)
    return runs


def _results(path: Path) -> dict:
    return json.loads(path.read_text())


def test_an_episode_made_under_other_settings_is_run_again(tmp_path, caplog):
    """Bad 3: max_steps=10, then max_steps=300 into the same out=: the second runs its episode (it used to reuse the
    10-step one and record 300); a third, alike, reuses it; a torn file is run again, not a traceback."""
    out = tmp_path / "eval"
    args = ["evaluate", "ckpt=oracle", f"out={out}", *TINY, *ONE]
    assert main([*args, "algorithm.max_steps=10"]) == 0
    episode = out / "oracle" / "episodes" / "table-room-seed0.json"
    first = _results(episode)
    assert first["steps"] == 10 and first["key"]["settings"]["algorithm.max_steps"] == 10
    caplog.set_level(logging.INFO, logger="ulrzoo")
    assert main([*args, "algorithm.max_steps=300"]) == 0
    assert any("algorithm.max_steps=10 (now 300)" in r.getMessage() for r in caplog.records)
    second, results = _results(episode), _results(out / "oracle" / "results.json")
    assert second["key"]["settings"]["algorithm.max_steps"] == 300 and second["steps"] > 10 and second["success"]
    assert results["nav"]["algorithm"]["max_steps"] == 300 and results["nav"]["trials"] == \
        {"planned": 1, "ran": 1, "reused": 0}
    assert results["summary"]["mean_steps"] == second["steps"]
    assert main([*args, "algorithm.max_steps=300"]) == 0   # the same settings: reused
    assert _results(out / "oracle" / "results.json")["nav"]["trials"] == {"planned": 1, "ran": 0, "reused": 1}
    episode.write_text(episode.read_text()[:40])           # torn, as by a kill during a non-atomic copy
    caplog.clear()
    assert main([*args, "algorithm.max_steps=300"]) == 0
    assert any("again: it is unreadable" in r.getMessage() for r in caplog.records)   # said, not silent
    assert _results(episode)["steps"] == second["steps"]
    assert _results(out / "oracle" / "results.json")["nav"]["trials"]["ran"] == 1


def test_two_evaluations_of_one_model_into_one_out_take_turns(tmp_path, caplog):
    """A second `nav evaluate` of the same model into the same out= waits for the first (it used to run every
    episode beside it, and the later results.json silently replaced the earlier), then reuses its episodes."""
    import threading
    import time

    from ulrzoo.core.io import folder_lock

    out = tmp_path / "eval"
    (out / "oracle").mkdir(parents=True)
    done = {}

    def second():
        done["rc"] = main(["evaluate", "ckpt=oracle", f"out={out}", *TINY, *ONE, "algorithm.max_steps=10"])

    with caplog.at_level(logging.INFO, logger="ulrzoo"):
        with folder_lock(out / "oracle", "navigation evaluation") as waited:   # a first evaluation holds it
            assert waited is False
            t = threading.Thread(target=second)
            t.start()
            time.sleep(1.0)
            assert t.is_alive() and not (out / "oracle" / "episodes").exists()   # it waits; it runs nothing
        t.join(120)
    assert done["rc"] == 0 and _results(out / "oracle" / "results.json")["nav"]["trials"]["ran"] == 1
    assert any("another navigation evaluation is writing into" in r.getMessage() for r in caplog.records)
    assert sorted(p.name for p in (out / "oracle").iterdir()) == ["episodes", "results.json"]   # no lock file


def test_two_runs_sharing_a_last_name_keep_their_own_episodes_and_results(tmp_path, two_runs, capsys):
    """Bad 4: seed0's and seed1's models, one after the other into one out=: each its own folder (name + the
    model file's sha256), numbers and episodes; the first's results stay."""
    out = tmp_path / "eval"
    args = [f"out={out}", *TINY, *ONE, "algorithm.max_steps=20"]
    assert main(["evaluate", f"ckpt={two_runs[0]}", *args]) == 0
    assert main(["evaluate", f"ckpt={two_runs[1]}", *args]) == 0
    shas = [sha256_file(r / "weights.pt") for r in two_runs]
    files = sorted(out.glob("*/results.json"))
    assert [f.parent.name for f in files] == sorted(f"ours-{s[:8]}" for s in shas)
    first, second = (_results(out / f"ours-{s[:8]}" / "results.json") for s in shas)
    assert first["nav"]["model_sha256"] == shas[0] and second["nav"]["model_sha256"] == shas[1]
    assert first["summary"]["success"] == 1.0 and second["summary"]["success"] == 0.0   # not the first's numbers
    assert second["nav"]["trials"]["ran"] == 1
    for sha in shas:
        [ep] = (out / f"ours-{sha[:8]}" / "episodes").glob("*.json")
        assert _results(ep)["key"]["model"] == sha


def test_nav_writes_one_folder_per_model_under_ulrzoo_output_and_never_overwrites_silently(tmp_path, two_runs,
                                                                                           monkeypatch, caplog):
    """Bad 5 and outputs: `ulrzoo nav`'s default folder is <ULRZOO_OUTPUT>/nav/<name>-<sha8>/..., not ./outputs/nav/
    <last path component>/...: seed1's run leaves seed0's episode as it was. An episode replaced in an out= is a
    warning that says how it differed."""
    work, output = tmp_path / "cwd", tmp_path / "output"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("ULRZOO_OUTPUT", str(output))
    args = ["target=table", "start=room", *TINY, "algorithm.max_steps=20"]
    for run in two_runs:
        assert main([f"ckpt={run}", *args]) == 0
    shas = [sha256_file(r / "weights.pt") for r in two_runs]
    made = [output / "nav" / f"ours-{s[:8]}" / "table-room-seed0" / "episode.json" for s in shas]
    assert [_results(p)["success"] for p in made] == [True, False] and list(work.iterdir()) == []
    assert [_results(p)["key"]["model"] for p in made] == shas
    caplog.set_level(logging.INFO, logger="ulrzoo")
    assert main([f"ckpt={two_runs[1]}", *args, f"out={made[0].parent}"]) == 0   # seed1's model into seed0's folder
    [warning] = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert "holds another episode, which this one replaces: another model" in warning.getMessage()
    assert _results(made[0])["key"]["model"] == shas[1]
    caplog.clear()
    assert main([f"ckpt={two_runs[1]}", *args, "algorithm.max_steps=30", f"out={made[0].parent}"]) == 0
    assert "algorithm.max_steps=20 (now 30)" in caplog.text
    # paths.output_dir moves it, as a run's
    assert main(["ckpt=oracle", *args, f"paths.output_dir={tmp_path / 'elsewhere'}"]) == 0
    assert (tmp_path / "elsewhere" / "nav" / "oracle" / "table-room-seed0" / "episode.json").is_file()


def test_nav_evaluate_without_out_writes_under_ulrzoo_output(tmp_path, monkeypatch):
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("ULRZOO_OUTPUT", str(tmp_path / "output"))
    assert main(["evaluate", "ckpt=oracle", *TINY, *ONE, "algorithm.max_steps=10"]) == 0
    assert (tmp_path / "output" / "nav" / "eval" / "oracle" / "results.json").is_file()
    assert list(work.iterdir()) == []


def _no_episode(*_a, **_k):
    raise AssertionError("an episode ran before the check")


@pytest.mark.parametrize("command", [["target=table"], ["evaluate", *ONE]], ids=["nav", "evaluate"])
def test_an_unwritable_out_is_refused_before_any_episode(tmp_path, monkeypatch, capsys, command):
    monkeypatch.setattr(episode_module, "run_episode", _no_episode)
    monkeypatch.setattr(protocol, "run_episode", _no_episode)
    (tmp_path / "file").write_text("")
    head = command[:1] if command[0] == "evaluate" else []
    assert main([*head, "ckpt=oracle", *command[len(head):], *TINY, f"out={tmp_path / 'file' / 'sub'}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"cannot write to {tmp_path / 'file' / 'sub'} (out=)" in err
    if os.geteuid() != 0:   # root writes into a read-only folder anyway
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        assert main([*head, "ckpt=oracle", *command[len(head):], *TINY, f"out={ro / 'x'}"]) == 2
        assert "permission denied" in capsys.readouterr().err


@pytest.mark.parametrize("arg, words", [("seed=-1", "seed=-1: must be an integer >= 0"),
                                        ("seed=abc", "seed=abc: must be an integer >= 0"),
                                        ("start=-100,-100,0", "start pose (-100.00, -100.00) is outside the house")])
def test_bad_seeds_and_starts_are_one_line_naming_the_key(tmp_path, capsys, arg, words):
    """seed=-1 / seed=abc were tracebacks; start=-100,-100,0 is a value (X,Y,YAW), checked against the house."""
    assert main(["ckpt=oracle", "target=chair", arg, *TINY, f"out={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and not (tmp_path / "o").exists()


def test_a_folder_that_is_no_run_is_one_line(tmp_path, capsys):
    folder = tmp_path / "notarun"
    folder.mkdir()
    for args in ([f"ckpt={folder}", "target=chair"], ["evaluate", f"ckpt={folder}", *ONE]):
        assert main([*args, *TINY, f"out={tmp_path / 'o'}"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"ckpt={folder}" in err and "without weights.pt" in err
        assert "results.json and weights.pt" in err   # what a run folder holds


def test_zero_repeats_are_refused_up_front(tmp_path, capsys):
    assert main(["evaluate", "ckpt=oracle", *TINY, "protocol.repeats=0", f"out={tmp_path}"]) == 2
    assert "protocol.repeats=0: must be an integer >= 1" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
