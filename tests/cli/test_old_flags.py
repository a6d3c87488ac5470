"""The ``--flags`` of release 0.1 still work for one release, each with one warning naming its key=value form.

Every old flag every command declares is tried here against the new form; the end-to-end runs with old flags
are in the commands' own tests (weights, zoo list, report, prepare).
"""

from __future__ import annotations

import pytest

from ulrzoo.cli import bench, loader_bench, prepare, report, weights, zoo
from ulrzoo.cli.args import KeyValueArgs, UsageError, translate_old_flags

COMMANDS: dict[str, KeyValueArgs] = {"bench": bench.ARGS, "bench loader": loader_bench.ARGS, "report": report.ARGS,
                                     "zoo list": zoo.LIST, "weights": weights.ARGS, "prepare": prepare.ARGS}


def _value(args: KeyValueArgs, key: str) -> str:
    action = args.parser._option_string_actions[f"--{key}"]
    if action.choices:
        return str(list(action.choices)[-1])
    return "7" if action.type is int else "some/where"


def _base(args: KeyValueArgs) -> list[str]:
    """The arguments the command needs anyway (its positional words and required keys)."""
    return [_value(args, n) for n in args.positional] + [f"{k}={_value(args, k)}" for k in args.keys
                                                          if args._required(k)]


CASES = [(name, flag, new) for name, args in COMMANDS.items() for flag, new in args.old_flags.items()]


@pytest.mark.parametrize("name, flag, new", CASES, ids=[f"{n} {f}" for n, f, _ in CASES])
def test_each_old_flag_works_and_warns(name, flag, new, capsys):
    args = COMMANDS[name]
    base = [a for a in _base(args) if not a.startswith(f"{new.split('=')[0]}=")]
    if "=" in new:   # a switch
        old_argv, new_argv, shown = [*base, flag], [*base, new], new
    else:
        value = _value(args, new)
        old_argv, new_argv, shown = [*base, flag, value], [*base, f"{new}={value}"], f"{new}={value}"
    want = args.split(new_argv)
    assert capsys.readouterr().err == ""
    assert args.split(old_argv) == want
    assert capsys.readouterr().err == f"warning: {flag} is deprecated; use {shown}\n"
    key = new.split("=")[0]
    default = args.parser.get_default(key)
    assert want[0][key] != default and want[0][key] != (default or []), "the flag changes nothing"
    if "=" not in new:
        assert args.split([*base, f"{flag}={_value(args, new)}"]) == want   # --flag=VALUE, as argparse took it
    assert flag in args.usage() and "accepted for one release" in args.usage()


def test_every_command_with_flags_before_declares_them():
    declared = {name: set(args.old_flags) for name, args in COMMANDS.items()}
    assert declared["weights"] == {"--all", "--no-hash"}
    assert declared["report"] == {"--out", "--zoo-readme"}
    assert declared["zoo list"] == {"--table"}
    assert {"--deploy", "--ckpt", "--threads", "--out", "--scales", "--sam-ratios", "--where"} <= declared["bench"]
    assert {"--src", "--out", "--split", "--no-depth", "--force", "--labels40", "--split-file"} <= declared["prepare"]
    assert {"--make-fake", "--workers", "--batch", "--hr-size", "--force"} <= declared["bench loader"]


def test_the_translator(capsys):
    flags = {"--ckpt": "ckpt", "--deploy": "deploy=true", "--out": "out"}
    assert translate_old_flags(["--deploy", "--ckpt", "a", "--ckpt=b", "scales=quick", "--out", "my dir"], flags) \
        == ["deploy=true", "ckpt=a", "ckpt=b", "scales=quick", "out=my dir"]
    assert capsys.readouterr().err.splitlines() == ["warning: --deploy is deprecated; use deploy=true",
                                                    "warning: --ckpt is deprecated; use ckpt=a",   # once per flag
                                                    "warning: --out is deprecated; use out='my dir'"]
    assert translate_old_flags(["--other", "x"], flags) == ["--other", "x"]   # undeclared: the parser refuses it
    with pytest.raises(UsageError, match="--out needs a value"):
        translate_old_flags(["--out"], flags)
    with pytest.raises(UsageError, match="--deploy takes no value"):
        translate_old_flags(["--deploy=1"], flags)
    assert translate_old_flags(["--deploy"], flags, warn=False) == ["deploy=true"] and capsys.readouterr().err == ""


def test_bench_deploy_old_form_with_repeated_ckpt(capsys):
    old = bench.ARGS.split(["--deploy", "--ckpt", "R1", "--ckpt", "R2", "--threads", "1", "--out", "D",
                            "--scales", "quick"])
    assert old == bench.ARGS.split(["deploy=true", "ckpt=R1", "ckpt=R2", "threads=1", "out=D", "scales=quick"])
    assert old[0]["ckpt"] == ["R1", "R2"]
    assert capsys.readouterr().err.count("warning:") == 5
