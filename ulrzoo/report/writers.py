"""Render a `Table` as markdown (for people), CSV (for programs: one row per entry × metric) and LaTeX (booktabs).

Missing values are "—" in markdown, "---" in LaTeX and empty in CSV. Numbers keep full precision in CSV.
A cell with a 95% interval reads ``0.6279 [0.48, 0.76]``; in CSV a table with intervals gets the columns
``ours_ci95_low`` / ``ours_ci95_high``, and one with words in its cells (a verdict) a ``text`` column.
"""

from __future__ import annotations

import csv
import io

from ulrzoo.report.collect import Stat
from ulrzoo.report.tables import Cell, Column, Table

DASH = "—"
CSV_FIELDS = ("table", "entry", "label", "data", "scale", "metric", "ours_mean", "ours_std", "n", "paper", "diff",
              "runs")
CSV_CI_FIELDS = ("ours_ci95_low", "ours_ci95_high")   # only in tables with an interval, so the others' CSV is unchanged
CI_DECIMALS = 2   # an interval is ±0.1 or so at the privacy set's sizes: two decimals say all it can


def fmt(value: float | None, decimals: int, signed: bool = False) -> str:
    """A number with fixed decimals ('—' for None); `signed` puts '+' on positive differences."""
    if value is None:
        return DASH
    return f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"


def fmt_stat(stat: Stat | None, decimals: int, pm: str = " ± ") -> str:
    """'mean' for one run, 'mean ± std' for several, then ' [low, high]' where it has a 95% interval; '—' when
    not run."""
    if stat is None:
        return DASH
    text = fmt(stat.mean, decimals)
    text = text if stat.std is None else f"{text}{pm}{fmt(stat.std, decimals)}"
    if stat.ci95 is not None:
        low, high = stat.ci95
        text += f" [{fmt(low, CI_DECIMALS)}, {fmt(high, CI_DECIMALS)}]"
    return text


def _headers(table: Table) -> list[str]:
    out = ["method", "n"]
    for col in table.columns:
        out += [col.header] + ([f"{col.header} paper"] if col.paper else []) + ([f"{col.header} Δ"] if col.diff else [])
    return out


def _cells(cell: Cell, col: Column, pm: str) -> list[str]:
    ours = cell.text if cell.text is not None else fmt_stat(cell.ours, col.decimals, pm)
    out = [ours] + ([fmt(cell.paper, col.decimals)] if col.paper else [])
    return out + ([fmt(cell.diff, col.decimals, signed=True)] if col.diff else [])


def _body(table: Table, pm: str = " ± ") -> list[list[str]]:
    return [[row.label, str(row.n) if row.n else DASH] + [c for col in table.columns
                                                          for c in _cells(row.cells[col.key], col, pm)]
            for row in table.rows]


def to_markdown(table: Table) -> str:
    """A markdown section: title, caption, the table (ours, paper, Δ per metric) and notes."""
    lines = [f"## {table.title}", "", table.caption, ""]
    headers = _headers(table)
    lines.append("| " + " | ".join(headers) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(headers) - 1)) + "|")
    lines += ["| " + " | ".join(cells) + " |" for cells in _body(table)]
    if not table.rows:
        lines.append("| (no runs) |" + " |" * (len(headers) - 1))
    if table.notes:
        lines += [""] + [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


def to_csv(table: Table) -> str:
    """One line per row × metric: ours_mean, ours_std (empty for one run), n, paper, diff; full precision. A table
    with intervals adds ours_ci95_low / ours_ci95_high after ours_std; one with words in its cells adds text."""
    cells = [c for row in table.rows for c in row.cells.values()]
    with_ci = any(c.ours is not None and c.ours.ci95 is not None for c in cells)
    with_text = any(c.text is not None for c in cells)
    at = CSV_FIELDS.index("ours_std") + 1
    fields = (*CSV_FIELDS[:at], *(CSV_CI_FIELDS if with_ci else ()), *CSV_FIELDS[at:], *(("text",) if with_text else ()))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    blank = lambda v: "" if v is None else repr(float(v))  # noqa: E731
    for row in table.rows:
        for col in table.columns:
            cell = row.cells[col.key]
            ours = cell.ours
            line = {
                "table": table.name, "entry": row.entry or "", "label": row.label, "data": row.data or "",
                "scale": row.scale or "", "metric": col.key,
                "ours_mean": blank(ours.mean if ours else None), "ours_std": blank(ours.std if ours else None),
                "n": ours.n if ours else 0, "paper": blank(cell.paper), "diff": blank(cell.diff),
                "runs": ";".join(row.runs),
            }
            if with_ci:
                ci = ours.ci95 if ours is not None and ours.ci95 is not None else (None, None)
                line |= {"ours_ci95_low": blank(ci[0]), "ours_ci95_high": blank(ci[1])}
            if with_text:
                line["text"] = cell.text or ""
            writer.writerow(line)
    return buf.getvalue()


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
_LATEX_TEXT = {"—": "---", "±": r"$\pm$", "Δ": r"$\Delta$", "×": r"$\times$", "α": r"$\alpha$"}


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters and spell the few non-ASCII symbols the tables use."""
    out = "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))
    for symbol, macro in _LATEX_TEXT.items():
        out = out.replace(symbol, macro)
    return out


def to_latex(table: Table) -> str:
    """A table environment with a booktabs tabular; needs \\usepackage{booktabs}."""
    headers = _headers(table)
    spec = "l" + "r" * (len(headers) - 1)
    lines = [r"\begin{table}[t]", r"\centering", r"\footnotesize", f"\\caption{{{latex_escape(table.caption)}}}",
             f"\\label{{tab:ulrzoo-{table.name}}}", f"\\begin{{tabular}}{{{spec}}}", r"\toprule",
             " & ".join(latex_escape(h) for h in headers) + r" \\", r"\midrule"]
    lines += [" & ".join(latex_escape(c) for c in cells) + r" \\" for cells in _body(table)]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"
