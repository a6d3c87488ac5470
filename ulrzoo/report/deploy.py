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


LEAD_AGREEMENT = 0.995   # a backend leads only if it keeps this share of eager fp32's labels (issue #27)


def lead_rows(rows: list[dict], min_agreement: float = LEAD_AGREEMENT) -> list[dict]:
    """Per model and scale, in the rows' order: its fastest backend x precision that keeps at least
    `min_agreement` of eager fp32's labels (eager fp32 itself always qualifies)."""
    best: dict[tuple, dict] = {}
    for r in rows:
        if (r.get("label_agreement") or 0.0) >= min_agreement:
            key = (r["model"], r["scale"])
            if key not in best or r["fps"] > best[key]["fps"]:
                best[key] = r
    return list(best.values())


def lead_text(r: dict) -> str:
    """'ours [medium]: onnx fp32, 63.44 frames/s on 2 thread(s), labels 100.00% = fp32 (the fastest that keeps
    >= 99.5%)': a lead row."""
    return (f"{r['model']} [{r['scale']}]: {r['backend']} {r['precision']}, {r['fps']:.2f} frames/s on "
            f"{r['threads']} thread(s), labels {100 * r['label_agreement']:.2f}% = fp32 (the fastest that keeps "
            f">= {100 * LEAD_AGREEMENT:.1f}%)")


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
               "load. Label agreement and mIoU (change) are on a trained model's test split; a random-weight "
               "row's agreement is on frames of the synthetic test split (no mIoU). Not in the paper.")
    notes = [f"Lead, {lead_text(r)}" for res in results for r in lead_rows(res["deploy"]["rows"])]
    notes += [f"Command: {res['deploy']['command']}" for res in results if res["deploy"].get("command")]
    return Table("deploy", "Deployment speed by backend and precision (not in the paper)", COLUMNS, rows, caption,
                 notes)
