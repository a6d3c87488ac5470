"""`ulrzoo report DIR...`: the paper's tables and figures, ours beside the paper's, from run folders.

collect (find and group results) -> tables (rows and cells) -> writers (md / csv / tex) and figures (png / pdf);
readme writes the zoo README (only when asked: zoo_readme=PATH); __main__ is the command.
Tables are keyed by the paper's numbers (table3 table4 table5 table6 table8 table11), plus ours and other.
"""

from ulrzoo.report.collect import Collection, Record, ReportInputError, RunResult, Stat, collect
from ulrzoo.report.tables import Table, build_tables

__all__ = ["Collection", "Record", "ReportInputError", "RunResult", "Stat", "Table", "build_tables", "collect"]
