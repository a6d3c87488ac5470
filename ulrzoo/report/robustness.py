"""The robustness table: each model's test mIoU / mAcc under its own degradation beside the same test split made
by another one (``ulrzoo eval ckpt=RUN degrade_test=sensor``: a bicubic-trained model under the native
16x16 sensor model of ``ulrzoo.data.sensor``).

A row pairs an evaluation record (kind 'robust') with the training runs of the same zoo entry, data set and scale;
the change is the mean of the per-seed differences, so a seed's model is compared only with itself.
"""

from __future__ import annotations

from ulrzoo.report.collect import Record, Stat, display_path
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table

METRICS = ("mIoU", "mAcc", "BF")
COLUMNS = tuple(col for m in METRICS for col in (
    Column(f"{m}_own", f"{m} (own degradation)", 4, **OURS_ONLY),
    Column(f"{m}_test", f"{m} (test degradation)", 4, **OURS_ONLY),
    Column(f"{m}_change", f"{m} change", 4, **OURS_ONLY)))


def _key(record: Record) -> tuple:
    return (record.name or record.label, record.data, record.scale)


def _paired_change(robust: Record, own: Record | None, metric: str) -> Stat | None:
    """Mean ± std over seeds of (degraded - own) for the seeds both records have."""
    if own is None:
        return None
    mine = {r.seed: r.value(metric) for r in own.runs}
    diffs = [r.value(metric) - mine[r.seed] for r in robust.runs
             if r.value(metric) is not None and mine.get(r.seed) is not None]
    return Stat.of(diffs)


def robustness_table(records: list[Record]) -> Table | None:
    """One row per model and test degradation that has an evaluation; None when no evaluation used degrade_test."""
    robust = [r for r in records if r.kind == "robust"]
    if not robust:
        return None
    own = {_key(r): r for r in records if r.kind == "run"}
    rows = []
    for record in robust:
        base = own.get(_key(record))
        cells = {}
        for m in METRICS:
            cells[f"{m}_own"] = Cell(base.stat(m) if base else None, None)
            cells[f"{m}_test"] = Cell(record.stat(m), None)
            cells[f"{m}_change"] = Cell(_paired_change(record, base, m), None)
        rows.append(Row(f"{record.label} [{record.scale}/{record.data}] under {record.degrade_test}", record.name,
                        cells, data=record.data, scale=record.scale,
                        runs=tuple(display_path(r.folder) for r in record.runs)))
    degradations = sorted({f"{r.degrade_test}: {run.results['eval'].get('degradation')}"
                           for r in robust for run in r.runs})
    caption = ("Robustness to the test frames' degradation: each model's test metrics under its own degradation "
               "(its run's test) and with the same test split's frames made by another one (ulrzoo eval "
               "ckpt=RUN degrade_test=NAME), at the model's LR size. The change pairs the two by seed "
               "(mean ± std of the per-seed differences). Not in the paper: its limitations name native ULR "
               "sensing hardware, which the sensor model stands in for.")
    return Table("robustness", "Robustness to a native 16x16 sensor (not in the paper)", COLUMNS, rows, caption,
                 [f"Test degradation {d}" for d in degradations])
