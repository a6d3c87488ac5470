"""`ulrzoo report DIR... [out=DIR] [zoo_readme=PATH]`: tables, figures, an index, the zoo README.

Writes under out (default <paths.output_dir>/reports/latest: outputs/reports/latest, or under $ULRZOO_OUTPUT, as
for runs):
  tables/<name>.md|.csv|.tex   named by the paper's table numbers: table3 (mIoU/mAcc/time), table4 (image and
                               region metrics), table5 (MPICD), table6 (zero-shot), table8 (privacy vs input
                               resolution), table11 (alpha ablation); then ours (other backbones) and other;
                               with a privacy evaluation (ulrzoo privacy) folder among the inputs also
                               table1 (raw P-non), table7 (SR P-non), table10 (per category), privacy_attack,
                               privacy_calibration, and Table 8's P-non column for the runs it scored; with
                               navigation evaluations (ulrzoo nav evaluate) table9; with deployment
                               benches (ulrzoo bench deploy=true out=DIR) deploy; claims (the paper's
                               orderings under a paired t-test over seeds) where both methods of a claim have runs;
                               robustness where an eval used degrade_test= (ulrzoo eval ... degrade_test=sensor)
  figures/<name>.png|.pdf      qualitative (Table 4's methods), alpha (Table 11), resolution and privacy (Table 8),
                               speed (mIoU against ms/frame: the runs' own times and the bench's backends),
                               privacy_examples (one image per category at each resolution and through each model);
                               a figure without inputs is skipped
  report.md                    an index linking every file, then every table in markdown
and, only with zoo_readme=PATH, the zoo README at PATH (the committed one: zoo_readme=baselines/README.md): a new
file, or in an existing one the part between its <!-- generated:begin --> and <!-- generated:end --> lines (the
rest, e.g. hand-written paragraphs, is kept verbatim; a file without those markers is refused).
Prints each path written; skipped figures, unfinished folders and left-out runs go to stderr. Folders holding
no finished run (no results.json below them), an out or zoo_readme that cannot be written, or a README without
markers are an error (exit status 2): nothing is written.
"""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, run_main
from ulrzoo.config.compose import default_output_dir
from ulrzoo.config.validation import unwritable
from ulrzoo.core.io import atomic_write_text
from ulrzoo.report.claims import claims_table
from ulrzoo.report.collect import Collection, ReportInputError, collect
from ulrzoo.report.deploy import deploy_table
from ulrzoo.report.figures import FigureOutcome, make_figures
from ulrzoo.report.nav import nav_tables
from ulrzoo.report.privacy import privacy_tables
from ulrzoo.report.readme import BEGIN, END, merge_readme, zoo_readme
from ulrzoo.report.robustness import robustness_table
from ulrzoo.report.tables import SPECS, Table, build_tables
from ulrzoo.report.writers import to_csv, to_latex, to_markdown
from ulrzoo.zoo.registry import OLD_TABLE_KEYS, ZooError, load_zoo, paper_references

WRITERS = {"md": to_markdown, "csv": to_csv, "tex": to_latex}


ARGS = KeyValueArgs(
    "ulrzoo report", positional={"dir": "run, sweep or eval folders (walked for results.json)"}, many=True,
    optional={"out": (None, "output folder (default: <paths.output_dir>/reports/latest)"),
              "paths.output_dir": (None, "where out defaults to (default: $ULRZOO_OUTPUT, else outputs)"),
              "zoo_readme": (None, "also write the zoo README here (e.g. baselines/README.md); default: none is written")},
    overrides=False, old_flags={"--out": "out", "--zoo-readme": "zoo_readme"}, doc=__doc__.split("\n", 2)[2])


def _links(paths: list[Path], base: Path) -> str:
    return " · ".join(f"[{p.suffix[1:]}]({os.path.relpath(p, base)})" for p in paths)


def stale_tables(out: Path) -> str | None:
    """A line on table files of the old names (zeroshot, resolution, alpha) that an older report left in `out`."""
    old = {o: n for o, n in OLD_TABLE_KEYS.items() if o not in SPECS}
    stale = sorted(p.name for o in old for p in (out / "tables").glob(f"{o}.*"))
    if not stale:
        return None
    return (f"{out / 'tables'}: {', '.join(stale)} are from an older report (now "
            + ", ".join(f"{o} is {n}" for o, n in old.items()) + "); this report did not write them: delete them")


def skipped_lines(found: Collection, figures: list[FigureOutcome], out: Path | None = None) -> list[str]:
    """What did not make it into the report, one line each (with `out`: old-named table files left there)."""
    lines = [f.message for f in figures if not f.paths]
    stale = stale_tables(out) if out is not None else None
    if stale:
        lines.append(stale)
    if found.unfinished:
        shown = ", ".join(map(str, found.unfinished[:5])) + (" ..." if len(found.unfinished) > 5 else "")
        lines.append(f"skipped {len(found.unfinished)} folder(s) without results.json (unfinished or not runs): {shown}")
    return lines + found.notes


def index_text(command: str, found: Collection, tables: list[tuple[Table, list[Path]]],
               figures: list[FigureOutcome], out: Path, readme: Path | None) -> str:
    """report.md: how it was made, what was read and skipped, links to every file, then the tables."""
    lines = ["# ulrzoo report", "", f"Generated by `{command}`.", "",
             f"Runs read: {sum(len(r.runs) for r in found.records)} in {len(found.records)} groups "
             "(entry × data × scale)."]
    lines += [f"- {line}" for line in skipped_lines(found, [])]
    lines += ["", "## Tables", ""] + [f"- {t.title}: {_links(files, out)}" for t, files in tables]
    lines += ["", "## Figures", ""]
    for fig in figures:
        lines.append(f"- {fig.message}" + (f": {_links(fig.paths, out)}" if fig.paths else ""))
        pngs = [p for p in fig.paths if p.suffix == ".png"]
        if pngs:
            lines += ["", f"  ![{fig.name}]({os.path.relpath(pngs[0], out)})", ""]
    if readme is not None:
        lines += ["", f"Zoo README: `{readme}`"]
    lines += ["", "---", ""] + [to_markdown(t) for t, _ in tables]
    return "\n".join(lines) + "\n"


def no_runs_message(dirs: list[str], found: Collection) -> str:
    """Why a report with no finished run is refused: the folders searched and what was in them."""
    lines = [(f"no run to report under {', '.join(map(str, dirs))}: searched every folder below them for "
              "results.json (a run or eval writes it last; stage results are left out); nothing was written.")]
    lines += [f"  {line}" for line in skipped_lines(found, [])]
    lines.append("  Give the run, sweep or eval folders, e.g. outputs/sweeps/table3 outputs/eval; a run still "
                 "training has no results.json yet.")
    return "\n".join(lines)


def write_report(argv: list[str]) -> list[Path]:
    """Build and write everything; returns the paths written (and prints them).

    Raises ReportInputError, before writing anything, when the folders hold no finished run.
    """
    return _write(*ARGS.split(argv))


def out_folder(settings: dict) -> Path:
    """``out``, else ``<paths.output_dir>/reports/latest`` (paths.output_dir: $ULRZOO_OUTPUT or outputs)."""
    if settings.get("out"):
        return Path(settings["out"])
    return Path(settings.get("paths.output_dir") or default_output_dir()) / "reports" / "latest"


def _check_writable(out: Path, readme: Path | None) -> None:
    """Before anything is written: the report folder and the README's folder can be made and written."""
    for key, folder in (("out", out), ("zoo_readme", None if readme is None else readme.parent)):
        problem = None if folder is None else unwritable(folder)
        if problem:
            shown = out if key == "out" else readme
            raise ReportInputError(f"{key}={shown}: cannot write there ({problem}); nothing was written: "
                                   f"choose another {key}=")
    if readme is not None and readme.exists() and not os.access(readme, os.W_OK):
        raise ReportInputError(f"zoo_readme={readme}: the file is not writable; nothing was written")


def _write(settings: dict, _overrides: list[str]) -> list[Path]:
    dirs, out = settings["dir"], out_folder(settings)
    zoo = load_zoo()
    found = collect(dirs, zoo)
    nav = nav_tables(dirs)   # Table 9, when navigation evaluations (ulrzoo nav evaluate) are given
    if not (found.records or found.privacy or nav or found.deploy):  # an empty or mistyped folder: no all-dash report
        raise ReportInputError(no_runs_message(dirs, found))
    # Only on request: a default path would rewrite the committed zoo README from whatever folders were given.
    asked_readme = settings["zoo_readme"] is not None and settings["zoo_readme"].lower() != "none"  # 'none': old "don't"
    readme = Path(settings["zoo_readme"]) if asked_readme else None
    _check_writable(out, readme)
    existing = readme.read_text() if readme is not None and readme.is_file() else None
    if existing is not None:
        merge_readme(existing, f"{BEGIN}\n{END}\n", readme)   # its markers, checked before anything is written
    written: list[Path] = []
    tables = []
    privacy = privacy_tables(found.privacy) if found.privacy else []   # only with a privacy evaluation among the inputs
    deploy = [deploy_table(found.deploy)] if found.deploy else []   # only with a deployment bench among the inputs
    claims = [t for t in (claims_table(found.records, zoo),) if t is not None]   # only where both sides have runs
    robust = [t for t in (robustness_table(found.records),) if t is not None]   # only with degrade_test evals
    for table in build_tables(found.records, zoo, paper_references()) + claims + robust + privacy + nav + deploy:
        files = [atomic_write_text(out / "tables" / f"{table.name}.{ext}", write(table)) for ext, write in WRITERS.items()]
        tables.append((table, files))
        written += files
    figures = make_figures(found.records, zoo, out / "figures", privacy=found.privacy, deploy=found.deploy)
    written += [p for f in figures for p in f.paths]
    asked = [f"zoo_readme={settings['zoo_readme']}"] if settings["zoo_readme"] else []
    command = "ulrzoo report " + shlex.join([*dirs, f"out={out}", *asked])   # in today's form, however it was typed
    if readme is not None:
        generated = zoo_readme(found.records, zoo, command, str(out))
        written.append(atomic_write_text(readme, merge_readme(existing, generated, readme)))
    written.append(atomic_write_text(out / "report.md", index_text(command, found, tables, figures, out, readme)))
    for line in skipped_lines(found, figures, out):
        print(line, file=sys.stderr)
    for path in written:
        print(path)
    return written


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 2 usage error or no run to report)."""
    return run_main(ARGS, _write, argv, errors=(ReportInputError, ZooError))


if __name__ == "__main__":
    sys.exit(main())
