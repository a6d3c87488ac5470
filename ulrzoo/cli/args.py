"""The argument toolkit of every ``ulrzoo`` subcommand: ``key=value`` arguments and one exit-status wrapper.

- ``KeyValueArgs``: a command's own keys (types, choices, required, repeatable), its positional words (subcommand
  words such as ``ulr2ss``, and paths such as report's folders; a named one may also be given as ``name=value``) and,
  with ``overrides=True``, config overrides handed on as they are. argparse checks the values underneath.
- ``translate_old_flags``: the ``--flags`` of release 0.1, still accepted for one release. Each command declares its
  old flags (``{"--zoo-readme": "zoo_readme", "--no-hash": "hash=false"}``: a bare key takes the flag's value, a
  ``key=value`` is a switch) and they become ``key=value`` arguments, with one warning line on stderr each.
- ``run_main``: the exit status of every ``main(argv)``: 0 ok (and after ``-h``/``--help``/``help`` printed the
  usage), 1 a runtime error, 2 a usage or config error; each error is one ``error: ...`` line on stderr.
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

_TRUE, _FALSE = ("true", "1", "yes"), ("false", "0", "no")
HELP = ("-h", "--help", "help")
# what may stand before the `=` of a key=value argument (own keys, and Hydra overrides: +key, ~key, a.b, group@pkg)
_KEY = re.compile(r"[+~]{0,2}[A-Za-z_][\w.@-]*")


def is_setting(word: str) -> bool:
    """A key=value word; a path that holds '=' (runs/seed=0, a run folder named by its overrides) is not one."""
    key, sep, _ = word.partition("=")
    return bool(sep) and bool(_KEY.fullmatch(key))


def boolean(value: str) -> bool:
    """argparse type for true/false values."""
    if value.lower() in _TRUE:
        return True
    if value.lower() in _FALSE:
        return False
    raise argparse.ArgumentTypeError(f"must be true or false, got {value!r}")


def non_negative_int(value: str) -> int:
    """argparse type for counts where 0 means "the default" (threads=0)."""
    try:
        number = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value!r}") from None
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value!r}")
    return number


class UsageError(ValueError):
    """Bad command-line arguments (exit status 2)."""


def wants_help(argv: Sequence[str]) -> bool:
    return any(a in HELP for a in argv)


def translate_old_flags(argv: Sequence[str], old_flags: Mapping[str, str], warn: bool = True) -> list[str]:
    """``argv`` with each declared old ``--flag`` (``--flag VALUE``, ``--flag=VALUE``, or a switch) as its
    ``key=value``; one ``warning: --flag is deprecated; use key=value`` line on stderr per flag used.

    ``old_flags``: flag -> the key it becomes (the flag takes a value), or -> ``key=value`` (a switch: the flag
    alone means that). Raises UsageError for a value flag without its value, or a switch given one.
    """
    out: list[str] = []
    warned: set[str] = set()
    args = list(argv)
    while args:
        arg = args.pop(0)
        flag, eq, inline = arg.partition("=")
        if not arg.startswith("--") or flag not in old_flags:
            out.append(arg)
            continue
        new = old_flags[flag]
        if "=" in new:   # a switch
            if eq:
                raise UsageError(f"{flag} takes no value (now: {new})")
            out.append(new)
            shown = new
        else:
            if not eq:
                if not args:
                    raise UsageError(f"{flag} needs a value (now: {new}=VALUE)")
                inline = args.pop(0)
            out.append(f"{new}={inline}")
            shown = f"{new}={shlex.quote(inline)}"
        if warn and flag not in warned:
            warned.add(flag)
            print(f"warning: {flag} is deprecated; use {shown}", file=sys.stderr)
    return out


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # raise instead of exiting: the caller prints and returns 2
        raise UsageError(message)


def _shown_default(default: Any) -> str:
    if isinstance(default, bool):
        return f" (default: {str(default).lower()})"
    return "" if default in (None, "") or default == [] else f" (default: {default})"


class KeyValueArgs:
    """A command's arguments: ``key=value`` keys, positional words, config overrides, old ``--flags``.

    Args:
        prog: the command, for the usage line.
        required: key -> help.
        optional: key -> (default, help).
        types: key (or positional) -> argparse type (e.g. ``boolean``, ``int``); default str.
        choices: key (or positional) -> the allowed values.
        overrides: other ``key=value`` arguments are config overrides (eval) instead of errors (predict).
        extra: a paragraph after the keys in the help.
        positional: name -> help, the words in order (all required; a single one may also be given as name=value).
        many: the last positional takes one or more words (a list).
        repeat: keys that may be given more than once (a list, in order; default []).
        old_flags: the old ``--flags`` still accepted, see ``translate_old_flags``.
        doc: a description printed between the usage line and the keys.
    """

    def __init__(self, prog: str, required: Mapping[str, str] | None = None,
                 optional: Mapping[str, tuple[Any, str]] | None = None,
                 types: Mapping[str, Callable] | None = None, choices: Mapping[str, Sequence] | None = None,
                 overrides: bool = True, extra: str = "", *, positional: Mapping[str, str] | None = None,
                 many: bool = False, repeat: Iterable[str] = (), old_flags: Mapping[str, str] | None = None,
                 doc: str = "") -> None:
        required, optional, positional = dict(required or {}), dict(optional or {}), dict(positional or {})
        types, choices = dict(types or {}), dict(choices or {})
        self.prog, self.overrides, self.extra, self.doc = prog, overrides, extra, doc
        self.positional, self.many, self.repeat = list(positional), many, set(repeat)
        self.old_flags = dict(old_flags or {})
        self.keys = list(required) + list(optional)
        self._help = positional | required | {k: h + _shown_default(d) for k, (d, h) in optional.items()}
        self.parser = _Parser(prog=prog, add_help=False)
        for name in self.positional:
            last = many and name == self.positional[-1]
            self.parser.add_argument(f"--{name}", required=True, type=types.get(name, _non_empty),
                                     choices=choices.get(name), action="append" if last else "store")
        for key in required:
            self.parser.add_argument(f"--{key}", required=True, type=types.get(key, _non_empty),
                                     choices=choices.get(key), action="append" if key in self.repeat else "store")
        for key, (default, _) in optional.items():
            self.parser.add_argument(f"--{key}", default=default, type=types.get(key, str), choices=choices.get(key),
                                     action="append" if key in self.repeat else "store")
        self._choices = choices

    def _word(self, name: str) -> str:
        options = self._choices.get(name)
        word = "|".join(map(str, options)) if options else name.upper()
        return word + ("..." if self.many and name == self.positional[-1] else "")

    def usage(self) -> str:
        line = [self.prog, *map(self._word, self.positional)]
        line += [(f"{k}={self._value(k)}" if self._required(k) else f"[{k}={self._value(k)}]")
                 + (" ..." if k in self.repeat else "") for k in self.keys]
        lines = ["usage: " + " ".join(line + (["[overrides...]"] if self.overrides else []))]
        if self.doc:
            lines += ["", self.doc.strip("\n")]
        width = max([len(self._word(n)) for n in self.positional] + [len(k) + 6 for k in self.keys] + [0])
        lines += ["", "arguments:"] if self._help else []
        lines += [f"  {self._word(n):<{width}}  {self._help[n]}" for n in self.positional]
        lines += [f"  {k + '=VALUE':<{width}}  {self._help[k]}" + ("  (repeatable)" if k in self.repeat else "")
                  for k in self.keys]
        if self.extra:
            lines += ["", self.extra]
        if self.old_flags:
            old = ", ".join(f"{flag} -> {new if '=' in new else new + '=VALUE'}" for flag, new in self.old_flags.items())
            lines += ["", f"old flags, accepted for one release with a warning: {old}"]
        return "\n".join(lines)

    def _value(self, key: str) -> str:
        action = self.parser._option_string_actions[f"--{key}"]
        return "true|false" if action.type is boolean else "|".join(map(str, action.choices)) if action.choices else "..."

    def _required(self, key: str) -> bool:
        return bool(self.parser._option_string_actions[f"--{key}"].required)

    def split(self, argv: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
        """-> (own settings, positionals included; config overrides); raises UsageError."""
        argv = translate_old_flags(argv, self.old_flags) if self.old_flags else list(argv)
        named: dict[str, str] = {}
        own: list[str] = []
        words: list[str] = []
        overrides: list[str] = []
        single = self.positional[:-1] if self.many else self.positional
        for arg in argv:
            key, sep, value = arg.partition("=")
            if sep and (key in self.keys or key in single):
                if key in named and key not in self.repeat:
                    raise UsageError(f"argument {key!r} given twice")
                named[key] = value
                own.append(f"--{key}={value}")
            elif self.positional and not is_setting(arg):
                words.append(arg)   # a subcommand word or a path (a path may hold '=': runs/seed=0)
            elif self.overrides and (sep or arg.startswith("~")):
                overrides.append(arg)
            elif arg.startswith("-"):
                raise UsageError(f"unknown option {arg!r}: this command takes key=value arguments")
            elif not sep or not key:
                raise UsageError(f"argument {arg!r} is not key=value")
            else:
                raise UsageError(f"unknown argument {key!r} (known: {', '.join(self.keys)})")
        open_slots = [n for n in self.positional if n not in named]
        for i, word in enumerate(words):
            if i < len(open_slots):
                name = open_slots[i]
            elif self.many and open_slots and open_slots[-1] == self.positional[-1]:
                name = open_slots[-1]
            else:
                raise UsageError(f"unexpected argument {word!r}")
            own.append(f"--{name}={word}")
        try:
            settings = vars(self.parser.parse_args(own))
        except UsageError as err:
            raise UsageError(str(err).replace("--", "").replace("the following arguments are required",
                                                                "missing required arguments")) from None
        for key in self.repeat:
            settings[key] = settings[key] or []
        return settings, overrides

    def parse(self, argv: Sequence[str]) -> tuple[dict[str, Any], list[str]] | int:
        """The settings and overrides, or an exit status after printing the help (0) or a usage error (2)."""
        if wants_help(argv):
            print(self.usage())
            return 0
        try:
            return self.split(argv)
        except UsageError as err:
            print(f"error: {err}\n{self.usage()}", file=sys.stderr)
            return 2


def run_main(usage: str | KeyValueArgs, work: Callable[..., Any], argv: Sequence[str] | None,
             errors: tuple[type[BaseException], ...] = (), runtime: tuple[type[BaseException], ...] = ()) -> int:
    """The exit status of a subcommand: every ``main(argv)`` returns ``run_main(...)``.

    ``-h``/``--help``/``help`` among the arguments: the usage on stdout, 0. With a ``KeyValueArgs`` the arguments
    are parsed first and ``work(settings, overrides)`` runs, else ``work(argv)``. A UsageError: ``error: ...`` and
    the usage on stderr, 2; one of ``errors`` (bad input the user can fix: a config error): ``error: ...``, 2; one
    of ``runtime``: ``error: ...``, 1. Otherwise ``work``'s own status (None: 0).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    text = usage.usage if isinstance(usage, KeyValueArgs) else (lambda: usage)
    if wants_help(argv):
        print(text())
        return 0
    try:
        if isinstance(usage, KeyValueArgs):
            status = work(*usage.split(argv))
        else:
            status = work(argv)
    except UsageError as err:
        print(f"error: {err}\n\n{text()}", file=sys.stderr)
        return 2
    except errors as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except runtime as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return status if isinstance(status, int) and not isinstance(status, bool) else 0   # e.g. a path written: 0


def _non_empty(value: str) -> str:
    if not value:
        raise argparse.ArgumentTypeError("needs a value")
    return value
