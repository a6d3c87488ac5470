"""`ulrzoo zoo list [table=T] | show NAME | run NAME [overrides...] | card RUN`: the baseline zoo's command.

`run` is exactly `python -m ulrzoo <the entry's overrides> zoo=NAME <your overrides>`, with your override of a
key the entry sets replacing the entry's; its exit status is the run's.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from collections.abc import Sequence

from ulrzoo.cli.args import KeyValueArgs, UsageError, is_setting, run_main
from ulrzoo.train.sweeper import entry_overrides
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
    rows: list[tuple[str, ...]] = [("name", "label", "tables", *MAIN_METRICS, "overrides")]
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


CARD = KeyValueArgs(
    "ulrzoo zoo card", optional={"run": (None, "a finished run folder: its README.md model card goes beside weights.pt"),
                                 "privacy": (None, "privacy evaluation folders whose SR rows name the run"),
                                 "report": (None, "a committed report folder (tables/*.csv): a card per entry with "
                                                  "results, in REPORT/cards/NAME/README.md"),
                                 "privacy_report": (None, "with report=: a privacy report folder (tables/table8.csv)"),
                                 "entry": (None, "with report=: only this entry"),
                                 "readme": (None, "with report=: link each card from this zoo README's table")},
    repeat=("privacy",), overrides=False)
LIST = KeyValueArgs("ulrzoo zoo list", optional={"table": (None, "only the rows of this table, with its numbers")},
                    choices={"table": TABLES}, overrides=False, old_flags={"--table": "table"})
SHOW = KeyValueArgs("ulrzoo zoo show", positional={"name": "a zoo entry (ulrzoo zoo list)"}, overrides=False)
USAGE = f"""usage: ulrzoo zoo list [table=T] | show NAME | run NAME [overrides...]

{__doc__.split(chr(10), 2)[2].strip()}

  list [table=T]          the entries, with the paper's mIoU/mAcc (T: {' | '.join(TABLES)})
  show NAME               an entry's overrides, command and paper numbers
  run NAME [overrides]    run an entry: python -m ulrzoo <entry overrides> zoo=NAME <overrides> (Hydra's flags too)
  card RUN [privacy=DIR]  write RUN/README.md, a Hugging Face model card (entry, settings, data, metrics per seed,
                          intended use, privacy rows, how to load); card report=DIR: one per entry of a report

old flags, accepted for one release with a warning: list --table T -> list table=T"""


def _zoo(argv: list[str]) -> int:
    action, rest = (argv[0], argv[1:]) if argv else ("", [])
    if action == "list":
        table = LIST.split(rest)[0]["table"]
        print(format_list(entries_in(table) if table else list(load_zoo().values()), table))
        return 0
    if action == "show":
        print(format_show(get_entry(SHOW.split(rest)[0]["name"])))
        return 0
    if action == "run":
        if not rest or "=" in rest[0] or rest[0].startswith("-"):
            raise UsageError("zoo run needs the entry's NAME first")
        return run_entry(get_entry(rest[0]), rest[1:])
    if action == "card":
        return _card(CARD.split([a if is_setting(a) else f"run={a}" for a in rest])[0])
    raise UsageError(f"unknown zoo command {action!r}" if action else "give list, show NAME, run NAME or card RUN")


def _card(settings: dict) -> int:
    from ulrzoo.zoo import card

    if bool(settings["run"]) == bool(settings["report"]):
        raise UsageError("zoo card needs a run folder (RUN) or report=DIR, not both")
    if settings["run"]:
        print(card.write(card.from_run(settings["run"], settings["privacy"]), settings["run"]))
        return 0
    zoo = load_zoo()
    names = [settings["entry"]] if settings["entry"] else card.report_entries(settings["report"])
    written = {}
    for name in names:
        entry = get_entry(name, zoo)
        made = card.from_report(settings["report"], entry.name, zoo, _resolved, settings["privacy_report"])
        written[name] = card.write(made, f"{settings['report']}/cards/{name}")
        print(written[name])
    if settings["readme"]:
        print(f"{settings['readme']}: {card.link_cards(settings['readme'], written)} rows link their card")
    return 0


def _resolved(entry: ZooEntry, scale: str) -> dict:
    """The entry's resolved config at the report's scale (its key settings go into the card)."""
    from omegaconf import OmegaConf

    from ulrzoo.config.compose import compose

    cfg = compose([*entry.overrides, f"scale={scale or 'quick'}", "weights.search_caches=false"])
    resolved = OmegaConf.to_container(cfg, resolve=True)
    return resolved if isinstance(resolved, dict) else {}


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (2 for an unknown entry or a malformed zoo file), or the run's."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # `run NAME`'s own arguments go on to Hydra as they are (its flags and its --help too)
    head, tail = (argv[:2], argv[2:]) if argv[:1] == ["run"] else (argv, [])
    from ulrzoo.zoo.card import CardError

    return run_main(USAGE, lambda args: _zoo(args + tail), head, errors=(ZooError, CardError))


if __name__ == "__main__":
    sys.exit(main())
