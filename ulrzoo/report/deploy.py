"""The deployment table, from ``ulrzoo bench deploy=true out=DIR`` results.

The table lists every model x backend x precision of each bench run: ms/frame, frames/s, GFLOP, the ratio to
eager fp32 of the same run, and (for trained models) the label agreement with fp32 and the test mIoU. The speed
figure (``figures.speed_figure``) plots the same rows. Times taken at different moments or on different machines
are not comparable; the ratios of one bench run are the claim.
"""

from __future__ import annotations

from ulrzoo.report.collect import Stat, display_path
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table

COLUMNS = (Column("ms", "ms/frame", 1, **OURS_ONLY), Column("fps", "frames/s", 2, **OURS_ONLY),
           Column("gflop", "GFLOP", 1, **OURS_ONLY), Column("speedup", "vs eager fp32", 2, **OURS_ONLY),
           Column("label_agreement", "labels = fp32", 4, **OURS_ONLY), Column("mIoU", "mIoU", 4, **OURS_ONLY),
           Column("mIoU_change_points", "mIoU change (pt)", 2, **OURS_ONLY))


def row_label(r: dict) -> str:
    return f"{r['model']} [{r['scale']}] {r['backend']} {r['precision']}"


def deploy_table(results: list[dict]) -> Table:
    """One row per model x backend x precision of every bench run given."""
    rows = []
    for res in results:
        for r in res["deploy"]["rows"]:
            cells = {c.key: Cell(Stat.of([r.get(c.key)]), None) for c in COLUMNS}
            rows.append(Row(row_label(r), None, cells, scale=r.get("scale"), runs=(display_path(res["_path"]),)))
    machines = "; ".join(sorted({f"{res['deploy'].get('cpu')}, {res['deploy'].get('date')}" for res in results}))
    threads = sorted({str(r.get("threads")) for res in results for r in res["deploy"]["rows"]})
    caption = ("Deployment: every backend x precision at batch 1 (uint8 16x16 frame in, labels out), median "
               f"ms/frame after a warm-up, {'/'.join(threads)} thread(s); on {machines}. 'vs eager fp32' is the "
               "ratio within one bench run, the only speed claim; absolute times depend on the machine and its "
               "load. Label agreement and mIoU (change) are on the trained model's test split; random-weight "
               "rows (time only) have none. Not in the paper.")
    notes = [f"Command: {res['deploy']['command']}" for res in results if res["deploy"].get("command")]
    return Table("deploy", "Deployment speed by backend and precision (not in the paper)", COLUMNS, rows, caption,
                 notes)
