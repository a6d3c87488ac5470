"""`python -m ulrzoo.zoo list [--table T] | show NAME | run NAME [overrides...]`: the baseline zoo's command.

`run` is exactly `python -m ulrzoo <the entry's overrides> zoo=NAME <your overrides>`, with your override of a
key the entry sets replacing the entry's; its exit status is the run's.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from collections.abc import Sequence

from ulrzoo.sweeper import entry_overrides
from ulrzoo.zoo.registry import TABLES, ZooEntry, ZooError, entries_in, get_entry, load_zoo

MAIN_METRICS = ("mIoU", "mAcc")
# Hydra's command-line flags that take a value: `run` passes them through with it, ahead of the overrides.
_HYDRA_VALUE_FLAGS = {"--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name", "-cn",
                      "--config-dir", "-cd", "--experimental-rerun"}


def _number(value) -> str:
    return "-" if value is None else f"{value:.4f}" if isinstance(value, float) else str(value)


def format_list(entries: Sequence[ZooEntry], table: str | None = None) -> str:
    """A text table of the entries: name, label, tables, the paper's mIoU/mAcc (of `table`, else of the
    entry's first table) and the overrides."""
    rows = [("name", "label", "tables", *MAIN_METRICS, "overrides")]
    for e in entries:
        numbers = e.paper.get(table or e.tables[0], {})
        rows.append((e.name, e.label, ",".join(e.tables), *(_number(numbers.get(m)) for m in MAIN_METRICS),
                     " ".join(e.overrides)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] for r in rows]
    source = f"table {table}" if table else "each entry's first table"
    return "\n".join([*lines, f"({len(entries)} entries; paper numbers of {source})"])


def run_argv(entry: ZooEntry, user_args: Sequence[str] = ()) -> list[str]:
    """The `python -m ulrzoo` arguments of a run of ``entry``: Hydra flags first, then the merged overrides."""
    flags, overrides = [], []
    args = list(user_args)
    while args:
        arg = args.pop(0)
        if arg.startswith("-"):
            flags.append(arg)
            if arg in _HYDRA_VALUE_FLAGS and args:
                flags.append(args.pop(0))
        else:
            overrides.append(arg)
    return [*flags, *entry_overrides(entry, overrides)]


def format_show(entry: ZooEntry) -> str:
    """The entry's overrides, the exact command that runs it and the paper's numbers of each of its tables."""
    lines = [f"{entry.name}  ({entry.label})",
             f"tables:    {', '.join(entry.tables)}",
             f"overrides: {shlex.join(entry.overrides)}",
             f"command:   python -m ulrzoo {shlex.join(run_argv(entry))}",
             "paper:" if entry.paper else "paper:     (not in the paper)"]
    for table, numbers in entry.paper.items():
        lines.append(f"  {table}: " + "  ".join(f"{k} {_number(v)}" for k, v in numbers.items()))
    return "\n".join(lines)


def run_entry(entry: ZooEntry, user_args: Sequence[str] = ()) -> int:
    """Run the entry through the Hydra entry point in a subprocess; returns its exit status."""
    argv = [sys.executable, "-m", "ulrzoo", *run_argv(entry, user_args)]
    print(f"[ulrzoo.zoo] python -m ulrzoo {shlex.join(argv[3:])}", file=sys.stderr, flush=True)
    return subprocess.call(argv)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m ulrzoo.zoo", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="the entries, with the paper's mIoU/mAcc")
    p_list.add_argument("--table", choices=TABLES, help="only the rows of this table, with its numbers")
    p_show = sub.add_parser("show", help="an entry's overrides, command and paper numbers")
    p_show.add_argument("name")
    p_run = sub.add_parser("run", help="run an entry: python -m ulrzoo <entry overrides> zoo=NAME <overrides>")
    p_run.add_argument("name")
    p_run.add_argument("overrides", nargs=argparse.REMAINDER, help="Hydra overrides (and flags such as -m)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (2 for an unknown entry or a malformed zoo file)."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            entries = entries_in(args.table) if args.table else list(load_zoo().values())
            print(format_list(entries, args.table))
            return 0
        entry = get_entry(args.name)
    except ZooError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.command == "show":
        print(format_show(entry))
        return 0
    return run_entry(entry, args.overrides)


if __name__ == "__main__":
    sys.exit(main())
