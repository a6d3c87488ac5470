"""`python -m ulrzoo.report DIR...`: the paper's tables and figures, ours beside the paper's, from run folders.

collect (find and group results) -> tables (rows and cells) -> writers (md / csv / tex) and figures (png / pdf);
readme regenerates the zoo README; __main__ is the command.
"""

from ulrzoo.report.collect import Collection, Record, ReportInputError, RunResult, Stat, collect
from ulrzoo.report.tables import Table, build_tables

__all__ = ["Collection", "Record", "ReportInputError", "RunResult", "Stat", "Table", "build_tables", "collect"]
