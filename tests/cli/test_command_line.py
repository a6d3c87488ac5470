"""The ``ulrzoo`` command: every subcommand listed and with a help, one exit-status wrapper, key=value parsing."""

from __future__ import annotations

import runpy
import subprocess
import sys

import pytest

from ulrzoo.cli import COMMANDS, main
from ulrzoo.cli.args import KeyValueArgs, UsageError, boolean, run_main

from helpers.paths import REPO


def test_help_lists_every_subcommand(capsys):
    assert main(["--help"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.split("subcommands:")[1].splitlines() if line.strip()]
    assert listed == list(COMMANDS)
    for word in ("-h", "help"):
        assert main([word]) == 0
        out = capsys.readouterr().out
        assert all(f"  {name} " in out for name in COMMANDS)


@pytest.mark.parametrize("name", [n for n in COMMANDS if n != "train"])
def test_every_subcommand_has_a_help_that_exits_0(name, capsys):
    assert main([name, "--help"]) == 0
    out = capsys.readouterr().out
    assert "usage" in out.lower() or name in out, out[:500]


def test_train_help_is_hydras_and_exits_0(capsys):
    try:   # Hydra prints its help and exits the process itself
        status = main(["train", "--help"])
    except SystemExit as exit_:
        status = exit_.code
    assert status in (0, None)
    assert "pipeline" in capsys.readouterr().out


def test_the_command_in_a_subprocess():
    done = subprocess.run([sys.executable, "-m", "ulrzoo", "--help"], capture_output=True, text=True, cwd=REPO,
                          timeout=120)
    assert done.returncode == 0 and all(name in done.stdout for name in COMMANDS)
    done = subprocess.run([sys.executable, "-m", "ulrzoo", "zoo", "list", "tabel=table6"], capture_output=True,
                          text=True, cwd=REPO, timeout=120)
    assert done.returncode == 2 and "unknown argument 'tabel'" in done.stderr


@pytest.mark.parametrize("package, expect", [("ulrzoo.weights", "usage: ulrzoo weights"),
                                             ("ulrzoo.zoo", "usage: ulrzoo zoo"),
                                             ("ulrzoo.report", "usage: ulrzoo report")])
def test_python_m_package_forwards_to_the_subcommand(package, expect, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [package, "--help"])
    with pytest.raises(SystemExit) as exit_:
        runpy.run_module(package, run_name="__main__")
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith(expect)


def test_bench_dispatches_loader(capsys):
    assert main(["bench", "loader", "--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: ulrzoo bench loader ROOT")
    assert main(["bench", "loader"]) == 2
    assert "missing required arguments: root" in capsys.readouterr().err


# ------------------------------------------------------------------ run_main: one exit-status convention
class Broken(RuntimeError):
    pass


ARGS = KeyValueArgs("ulrzoo demo", required={"ckpt": "a model"}, optional={"n": (1, "a number"), "fast": (False, "go")},
                    types={"n": int, "fast": boolean}, overrides=False)


def _work(settings, overrides):
    if settings["n"] == 7:
        raise Broken("seven")
    if settings["n"] == 8:
        raise LookupError("a config problem")
    if settings["n"] == 9:
        raise UsageError("n=9 is not allowed")
    return settings["n"] if settings["n"] > 1 else None


@pytest.mark.parametrize("argv, status, stream, text", [
    (["--help"], 0, "out", "usage: ulrzoo demo ckpt=... [n=...] [fast=true|false]"),
    (["help"], 0, "out", "usage: ulrzoo demo"),
    (["ckpt=a"], 0, "out", ""),
    (["ckpt=a", "n=3"], 3, "out", ""),                 # the command's own status
    (["ckpt=a", "n=7"], 1, "err", "error: seven"),      # a runtime error
    (["ckpt=a", "n=8"], 2, "err", "error: a config problem"),   # bad input the user can fix
    (["ckpt=a", "n=9"], 2, "err", "error: n=9 is not allowed"),   # a usage error raised by the work
    ([], 2, "err", "error: missing required arguments: ckpt"),
    (["ckpt=a", "n=x"], 2, "err", "invalid int value"),
    (["ckpt=a", "m=1"], 2, "err", "unknown argument 'm' (known: ckpt, n, fast)"),
    (["ckpt=a", "--fast"], 2, "err", "unknown option '--fast': this command takes key=value arguments"),
    (["ckpt=a", "ckpt=b"], 2, "err", "argument 'ckpt' given twice"),
    (["a.pt"], 2, "err", "argument 'a.pt' is not key=value"),
])
def test_run_main_exit_statuses(argv, status, stream, text, capsys):
    assert run_main(ARGS, _work, argv, errors=(LookupError,), runtime=(Broken,)) == status
    captured = capsys.readouterr()
    assert text in getattr(captured, stream)
    if status == 2 and text.startswith("error: missing"):
        assert "usage: ulrzoo demo" in captured.err   # a usage error shows the usage


def test_run_main_with_a_plain_usage_text(capsys):
    assert run_main("usage: x", lambda argv: len(argv), ["a", "b"]) == 2   # work(argv) for a command parsing its own
    assert run_main("usage: x", lambda argv: None, ["a=1", "-h"]) == 0 and capsys.readouterr().out == "usage: x\n"
    assert run_main("usage: x", lambda argv: "a path", []) == 0   # a non-status return is success


def test_positional_words_paths_and_repeatable_keys():
    args = KeyValueArgs("ulrzoo demo", positional={"kind": "k", "dir": "folders"}, many=True,
                        optional={"ckpt": ([], "models"), "out": ("o", "where")}, choices={"kind": ("a", "b")},
                        repeat=("ckpt",), overrides=False)
    settings, overrides = args.split(["a", "runs/seed=0", "x", "ckpt=1", "ckpt=2", "out=O"])
    assert settings == {"kind": "a", "dir": ["runs/seed=0", "x"], "ckpt": ["1", "2"], "out": "O"} and overrides == []
    assert args.split(["kind=b", "d"])[0]["kind"] == "b"     # a single positional may be named
    assert args.split(["a", "d"])[0]["ckpt"] == []
    with pytest.raises(UsageError, match="invalid choice: 'c'"):
        args.split(["c", "d"])
    with pytest.raises(UsageError, match="missing required arguments: dir"):
        args.split(["a"])
    over = KeyValueArgs("ulrzoo demo", optional={"all": (False, "")}, types={"all": boolean})
    assert over.split(["+pipeline=fjl", "all=true", "~seg.x", "paths.weights_dir=/w"]) == \
        ({"all": True}, ["+pipeline=fjl", "~seg.x", "paths.weights_dir=/w"])


def test_bench_deploy_form():
    from ulrzoo.cli.bench import ARGS as BENCH

    settings, _ = BENCH.split(["deploy=true", "ckpt=RUN1", "ckpt=RUN2", "threads=1", "out=DIR", "scales=quick"])
    assert settings["deploy"] is True and settings["ckpt"] == ["RUN1", "RUN2"] and settings["threads"] == 1
    assert (settings["out"], settings["scales"], settings["sam_ratios"]) == ("DIR", "quick", False)
    assert BENCH.split([])[0]["ckpt"] == []


def test_convert_takes_paths_as_words_or_keys(tmp_path, capsys):
    from ulrzoo.cli.convert import ARGS as CONVERT

    assert CONVERT.split(["ulr2ss", "a.pth", "b.pt"])[0] == CONVERT.split(["ulr2ss", "src=a.pth", "out=b.pt"])[0] == \
        {"format": "ulr2ss", "src": "a.pth", "out": "b.pt"}
    assert main(["convert", "ulr2ss", str(tmp_path / "none.pth"), str(tmp_path / "o.pt")]) == 1
    assert "not found" in capsys.readouterr().err
