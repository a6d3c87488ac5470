"""The ``key=value`` command lines of predict and eval, parsed by argparse.

Each ``key=value`` of the command's own keys becomes ``--key value`` for an ``argparse.ArgumentParser``
(types, choices, required keys, help); with ``overrides=True`` every other ``key=value`` is a config
override handed on as it is. ``-h``/``--help``/``help`` print the usage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping
from typing import Any

_TRUE, _FALSE = ("true", "1", "yes"), ("false", "0", "no")


def boolean(value: str) -> bool:
    """argparse type for true/false values."""
    if value.lower() in _TRUE:
        return True
    if value.lower() in _FALSE:
        return False
    raise argparse.ArgumentTypeError(f"must be true or false, got {value!r}")


def run_main(doc: str, work: Callable[[list[str]], Any], argv: list[str] | None,
             errors: tuple[type[BaseException], ...]) -> int:
    """The exit status of a ``python -m`` command: 0 after printing ``doc`` for -h/--help or when ``work(argv)``
    returns, 2 with one ``error: ...`` line on stderr for any of ``errors`` (bad input the user can fix)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(doc)
        return 0
    try:
        work(argv)
    except errors as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


class UsageError(ValueError):
    """Bad command-line arguments (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # raise instead of exiting: the caller prints and returns 2
        raise UsageError(message)


class KeyValueArgs:
    """A command's own ``key=value`` arguments.

    Args:
        prog: the command, for the usage line.
        required: key -> help.
        optional: key -> (default, help).
        types: key -> argparse type (e.g. ``boolean``); default str.
        choices: key -> the allowed values.
        overrides: other ``key=value`` arguments are config overrides (eval) instead of errors (predict).
        extra: a paragraph after the keys in the help.
    """

    def __init__(self, prog: str, required: Mapping[str, str], optional: Mapping[str, tuple[Any, str]],
                 types: Mapping[str, Callable] | None = None, choices: Mapping[str, tuple] | None = None,
                 overrides: bool = True, extra: str = "") -> None:
        self.prog, self.overrides, self.extra = prog, overrides, extra
        self.keys = list(required) + list(optional)
        usage = " ".join([prog, *(f"{k}=..." for k in required), *(f"[{k}=...]" for k in optional)]
                         + (["[overrides...]"] if overrides else []))
        self.parser = _Parser(prog=prog, usage=usage, add_help=False, epilog=extra,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
        for key, help_text in required.items():
            self.parser.add_argument(f"--{key}", required=True, help=help_text, metavar="VALUE",
                                     type=(types or {}).get(key, _non_empty))
        for key, (default, help_text) in optional.items():
            self.parser.add_argument(f"--{key}", default=default, help=f"{help_text} (default: {default})",
                                     metavar="VALUE", type=(types or {}).get(key, str),
                                     choices=(choices or {}).get(key))

    def usage(self) -> str:
        return self.parser.format_help().replace("--", "").replace(" VALUE", "=VALUE")

    def split(self, argv: list[str]) -> tuple[dict[str, Any], list[str]]:
        """-> (own settings, config overrides); raises UsageError."""
        own: list[str] = []
        seen: set[str] = set()
        overrides: list[str] = []
        for arg in argv:
            key, sep, value = arg.partition("=")
            if not sep or not key:
                raise UsageError(f"argument {arg!r} is not key=value")
            if key in self.keys:
                if key in seen:
                    raise UsageError(f"argument {key!r} given twice")
                seen.add(key)
                own += [f"--{key}", value]
            elif self.overrides:
                overrides.append(arg)
            else:
                raise UsageError(f"unknown argument {key!r} (known: {', '.join(self.keys)})")
        try:
            settings = vars(self.parser.parse_args(own))
        except UsageError as err:
            raise UsageError(str(err).replace("--", "").replace("the following arguments are required",
                                                                "missing required arguments")) from None
        return settings, overrides

    def parse(self, argv: list[str]) -> tuple[dict[str, Any], list[str]] | int:
        """The settings and overrides, or an exit status after printing the help (0) or a usage error (2)."""
        if any(a in ("-h", "--help", "help") for a in argv):
            print(self.usage())
            return 0
        try:
            return self.split(argv)
        except UsageError as err:
            print(f"error: {err}\n{self.usage()}", file=sys.stderr)
            return 2


def _non_empty(value: str) -> str:
    if not value:
        raise argparse.ArgumentTypeError("needs a value")
    return value
