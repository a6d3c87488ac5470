"""The paper's tables as data: rows of zoo entries, each cell ours (mean ± std), the paper's value and the gap.

Rows follow the zoo file's order, which is the paper's. An entry with no run gets a row of "—" so a
table always shows what is still to run. An entry run at several data sets or scales gets one row each.
Rendering (markdown, CSV, LaTeX) is in `ulrzoo.report.writers`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ulrzoo.report.collect import Record, ReportInputError, Stat, display_path
from ulrzoo.zoo import registry
from ulrzoo.zoo.registry import TABLES, ZooEntry, entries_in


@dataclass(frozen=True)
class Column:
    """A metric column: results.json key, header, decimals, whether a difference to the paper is shown, and
    whether the paper has such a number at all (no "paper" column for ulrzoo-only measurements)."""

    key: str
    header: str
    decimals: int = 4
    diff: bool = True
    paper: bool = True


OURS_ONLY = {"diff": False, "paper": False}   # Column settings of a measurement the paper has no number for


@dataclass(frozen=True)
class Cell:
    """Ours (None when not run or not computed) beside the paper's value (None when the paper has none); ``text``
    is a cell that holds words, not a number (a test's verdict), shown in place of ``ours``."""

    ours: Stat | None
    paper: float | None
    text: str | None = None

    @property
    def diff(self) -> float | None:
        if self.ours is None or self.paper is None:
            return None
        return self.ours.mean - self.paper


@dataclass
class Row:
    """One table row: a method (zoo entry or unmatched run group) at one data set and scale."""

    label: str
    entry: str | None
    cells: dict[str, Cell]
    data: str | None = None
    scale: str | None = None
    runs: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return max((c.ours.n for c in self.cells.values() if c.ours is not None), default=0)


@dataclass
class Table:
    """A titled table with its caption (which says on what scale and data our numbers are) and notes."""

    name: str
    title: str
    columns: tuple[Column, ...]
    rows: list[Row]
    caption: str
    notes: list[str] = field(default_factory=list)


M = {  # the metric columns, by results.json key
    "mIoU": Column("mIoU", "mIoU"), "mAcc": Column("mAcc", "mAcc"),
    "seconds_per_image": Column("seconds_per_image", "s/img"),
    "psnr": Column("psnr", "PSNR", 2), "ssim": Column("ssim", "SSIM"), "lpips": Column("lpips", "LPIPS"),
    "fid": Column("fid", "FID", 2), "ARI": Column("ARI", "ARI"), "covering": Column("covering", "Covering"),
    "BF": Column("BF", "BF"), "MPICD": Column("MPICD", "MPICD"), "P_non": Column("P_non", "P-non"),
    "alpha": Column("alpha", "alpha", 2, diff=False), "lr": Column("lr", "input px", 0, diff=False),
}


@dataclass(frozen=True)
class TableSpec:
    """What a table holds: the zoo table its rows come from, its metrics, which runs, and what the paper measured."""

    name: str
    title: str
    metrics: tuple[str, ...]
    kind: str = "run"  # 'eval' for the zero-shot table, 'in_domain' for evaluations on the models' own data sets
    paper_setting: str = "SUN RGB-D test split (667 images) at paper scale."
    # Where our number of a column comes from when it is not the run's metric of that name (Table 8's mIoU is
    # zero-shot on the privacy set, as the paper's is); the paper's number is always keyed by the column.
    source: dict[str, str] = field(default_factory=dict)

    def our_metric(self, metric: str) -> str:
        return self.source.get(metric, metric)


SPECS = {  # keyed by the paper's table numbers (the order of the paper's table environments), in the paper's order
    "table3": TableSpec("table3", "Table 3: mIoU, mAcc and inference time", ("mIoU", "mAcc", "seconds_per_image"),
                        paper_setting="SUN RGB-D test split; seconds per image on an RTX 4060 laptop GPU."),
    "table4": TableSpec("table4", "Table 4: image and region metrics of the best of each family",
                        ("psnr", "ssim", "lpips", "fid", "ARI", "covering", "BF", "mIoU", "mAcc")),
    "table5": TableSpec("table5", "Table 5: MPICD of the SR outputs", ("MPICD",),
                        paper_setting="SUN RGB-D test split, RGB in [0,1]."),
    "table6": TableSpec("table6", "Table 6: zero-shot evaluation", ("mIoU", "mAcc"), kind="eval",
                        paper_setting="a real-world set of 90 images with NYU-style labels."),
    "in_domain": TableSpec("in_domain", "Evaluations on the data set each model was trained on (not zero-shot)",
                           ("mIoU", "mAcc"), kind="in_domain",
                           paper_setting="the paper has no such evaluation (`ulrzoo eval` on the model's own data "
                                         "set, e.g. a larger test split)."),
    "table8": TableSpec("table8", "Table 8: privacy-segmentation trade-off across input resolutions",
                        ("lr", "mIoU", "mAcc", "P_non"),
                        paper_setting="zero-shot on its privacy set (readability-aware prompt).",
                        source={"mIoU": "privacy_mIoU", "mAcc": "privacy_mAcc"}),
    "table11": TableSpec("table11", "Table 11: alpha ablation, mIoU and mAcc vs the CE weight alpha",
                         ("alpha", "mIoU", "mAcc")),
    "ours": TableSpec("ours", "Beyond the paper: other backbones, heads and loss terms",
                      ("mIoU", "mAcc", "BF", "seconds_per_image"),
                      paper_setting="the paper has no numbers for these rows."),
    "other": TableSpec("other", "Other runs (not in the zoo)", ("mIoU", "mAcc", "seconds_per_image"),
                       paper_setting="no zoo entry matches these runs, so there is no paper value."),
}
TABLE_ORDER = tuple(SPECS)
PAPER_HR = 384  # the paper's HR crop side


def _describe(records: list[Record]) -> str:
    """'scale quick on synthetic (3 runs, seeds 0, 1)' for each data/scale combination among the records."""
    combos: dict[tuple, list] = {}
    for record in records:
        combos.setdefault((record.scale, record.data), []).extend(record.seeds)
    parts = [f"scale {s} on {d} ({len(seeds)} run{'s' * (len(seeds) != 1)}, "
             f"seeds {', '.join(map(str, sorted(set(seeds), key=str)))})" for (s, d), seeds in combos.items()]
    return "; ".join(parts) if parts else "no runs yet"


def _comparability(records: list[Record], spec: TableSpec) -> str:
    if not records:
        return ""
    off_scale = sorted({str(r.scale) for r in records if r.scale != "paper"})
    off_data = sorted({str(r.data) for r in records if r.data != "sunrgbd"}) if spec.kind == "run" else []
    if off_scale or off_data:
        why = []
        if off_scale:
            why.append(f"scale {', '.join(off_scale)} (CPU-sized models and training, not the paper's)")
        if off_data:
            why.append(f"data {', '.join(off_data)} (not SUN RGB-D)")
        return (f" Our numbers at {' and '.join(why)} are NOT comparable to the paper's; the difference "
                f"column only shows the gap.")
    return ""


def _cells(spec: TableSpec, record: Record | None, paper: dict) -> dict[str, Cell]:
    return {m: Cell(record.stat(spec.our_metric(m)) if record is not None else None, paper.get(m))
            for m in spec.metrics}


def _row(spec: TableSpec, entry: ZooEntry | None, record: Record | None, suffix: bool) -> Row:
    label = record.label if record is not None else entry.label
    if record is not None and suffix:
        label += f" [{record.scale}/{record.data}]"
    paper = dict(entry.paper.get(spec.name if spec.name in entry.tables else "", {})) if entry else {}
    if entry is not None and spec.name == "table8" and "lr" not in paper and entry.pipeline == "hr_seg":
        paper["lr"] = PAPER_HR  # HR input: the paper gives its resolution in the label (PP-SAM-384)
    return Row(label=label, entry=entry.name if entry else None, cells=_cells(spec, record, paper),
               data=record.data if record else None, scale=record.scale if record else None,
               runs=tuple(display_path(r.folder) for r in record.runs) if record else ())


def _notes(spec: TableSpec, records: list[Record]) -> list[str]:
    notes = []
    for metric in spec.metrics:
        for record in records:
            if record.stat(spec.our_metric(metric)) is None:
                for reason in record.missing_reasons(metric):
                    note = f"{M[metric].header} is — where not computed: {reason}"
                    if note not in notes:
                        notes.append(note)
    if "P_non" in spec.metrics and not any(r.stat("P_non") for r in records):
        notes.append("P-non is — for our runs: the privacy evaluation has not run (no results.json has a "
                     "`privacy` key).")
    elif "P_non" in spec.metrics:
        sources = sorted({f"{p.get('evaluator', 'recorded')} ({p.get('from', 'the run itself')})" for rec in records
                          for r in rec.runs if isinstance(p := r.results.get("privacy"), dict)})
        notes.append("Our P-non: " + "; ".join(sources) + ". The paper's: the readability-aware VLM prompt. "
                     "Our mIoU/mAcc are zero-shot on the same privacy set, as the paper's are (— where that set "
                     "has no segmentation labels).")
    if "seconds_per_image" in spec.metrics and records:
        devices = sorted({str((r.results.get("efficiency") or {}).get("device")) for rec in records for r in rec.runs})
        notes.append(f"Our seconds per image: batch 1, median after warm-up, on {', '.join(devices)}.")
    return notes


def build_table(spec: TableSpec, records: list[Record], zoo: dict[str, ZooEntry],
                references: dict | None = None) -> Table:
    """One table: a row per zoo entry of the table (per data/scale it was run at), plus reference rows."""
    mine = [r for r in records if r.kind == spec.kind]
    if spec.name == "other":
        used = [r for r in mine if r.entry is None]
        rows_src = [(None, r) for r in used]
    else:
        entries = entries_in(spec.name, zoo) if spec.name in TABLES else []  # in_domain: no zoo table
        rows_src = []
        for entry in entries:
            found = [r for r in mine if r.entry is not None and r.entry.name == entry.name]
            rows_src += [(entry, r) for r in found] or [(entry, None)]
        if spec.kind != "run":  # evaluations of methods outside the table's zoo entries
            rows_src += [(r.entry, r) for r in mine if r.entry is None or r.entry not in entries]
        used = [r for _, r in rows_src if r is not None]
    suffix = len({(r.scale, r.data) for r in used}) > 1
    rows = [_row(spec, e, r, suffix) for e, r in rows_src]
    for label, paper in ((references or {}).get(spec.name) or {}).items():
        rows.append(Row(label=label, entry=None, cells=_cells(spec, None, paper)))
    notes = _notes(spec, used)
    if spec.name == "table5" and (references or {}).get("table5"):
        notes.append("Reference rows (GT RGB) are the paper's MPICD of the ground-truth images; ours is not computed.")
    caption = (f"{spec.title}. Our runs: {_describe(used)}. Paper: {spec.paper_setting}"
               f"{_comparability(used, spec)}")
    return Table(name=spec.name, title=spec.title, columns=tuple(M[m] for m in spec.metrics), rows=rows,
                 caption=caption, notes=notes)


def check_paper_numbers(zoo: dict[str, ZooEntry], references: dict | None = None) -> None:
    """Every paper number of the zoo file lies under a table that reports that metric, else ReportInputError.

    Before the keys followed the paper's numbering, `table5` and `table6` held what table4 and table5 hold
    now; such a zoo file passes the registry's name check, and this refuses it instead of showing Table 4's
    numbers as MPICD. The message names each entry, its metrics and the table they belong under.
    """
    problems = []

    def check(owner: str, table: str, numbers: dict) -> None:
        spec = SPECS.get(table)
        extra = sorted(set(numbers) - set(spec.metrics)) if spec else sorted(numbers)
        if not extra:
            return
        fits = [n for n, s in SPECS.items() if n not in ("ours", "other") and set(numbers) <= set(s.metrics)]
        where = f"it belongs under {fits[0]}" if fits else f"tables are {', '.join(n for n in SPECS if n != 'other')}"
        has = f"{spec.title.split(':')[0]} reports {', '.join(spec.metrics)}" if spec else f"{table!r} is no table"
        problems.append(f"{owner}: paper numbers {', '.join(extra)} under {table} ({has}; {where})")

    for entry in zoo.values():
        for table, numbers in entry.paper.items():
            check(f"entry {entry.name!r}", table, numbers)
    for table, rows in (references or {}).items():
        for label, numbers in (rows or {}).items():
            check(f"references {table} {label!r}", table, numbers or {})
    if problems:
        shown = "; ".join(problems[:3]) + (f"; ... ({len(problems)} in all)" if len(problems) > 3 else "")
        renames = ", ".join(f"{old} is now {new}" for old, new in registry.OLD_TABLE_KEYS.items())
        raise ReportInputError(f"zoo file {registry.ZOO_FILE}: {shown}. Table keys follow the paper's numbering "
                               f"(old keys: {renames}); rename the keys in the zoo file.")


def build_tables(records: list[Record], zoo: dict[str, ZooEntry], references: dict | None = None) -> list[Table]:
    """Every table of the report, in TABLE_ORDER (after checking the zoo's paper numbers fit their tables)."""
    check_paper_numbers(zoo, references)
    return [build_table(SPECS[name], records, zoo, references) for name in TABLE_ORDER]
