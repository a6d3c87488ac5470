"""Table 9 (object-goal navigation, 40 trials) from the results.json files of ``ulrzoo nav evaluate``.

Rows follow the paper (FJL-Deep, MMT-Seg-DF, Ours, PP-SAM-384 on full-resolution frames), then the
ground-truth oracle (the ceiling of the algorithm itself, not in the paper). Success is beside the paper's
value; SPL, mean steps, temporal consistency and seconds per episode are beyond the paper.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ulrzoo.metrics.stats import mcnemar_exact, wilson_interval
from ulrzoo.report.collect import Stat
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table

# Table 9 of the paper: success rate over 40 trials (4 targets x 2 starts x 5 repeats), as fractions.
PAPER_TABLE9 = {"fjl-deep": 0.625, "mmtseg-df": 0.650, "ours": 0.850, "pp384-sam": 0.925}
ROWS = (("fjl-deep", "FJL-Deep"), ("mmtseg-df", "MMT-Seg-DF"), ("ours", "Ours"),
        ("pp384-sam", "PP-SAM-384 (full-resolution frames)"), ("oracle", "Oracle (ground-truth segmentation)"))
COLUMNS = (Column("success", "success"), Column("spl", "SPL", diff=False), Column("soft_spl", "SoftSPL", diff=False),
           Column("success_1m", "success 1 m", diff=False), Column("final_distance_m", "final dist. (m)", 2, diff=False),
           Column("mean_steps", "steps", 1, diff=False), Column("mean_collisions", "collisions", 1, diff=False),
           Column("temporal_consistency", "temp. consistency", diff=False),
           Column("seconds_per_episode", "s/episode", 1, diff=False),
           Column("trials", "trials", 0, **OURS_ONLY))   # what each row's numbers are over (the protocol may be cut)
PAPER_PROTOCOL = (4, 2, 5)   # targets x starts x repeats
# the comparisons the paper's Table 9 makes (its text: Ours beats both ULR baselines, the full-resolution PP-SAM is highest)
PAIRS = (("ours", "fjl-deep"), ("ours", "mmtseg-df"), ("ours", "pp384-sam"))
ALPHA = 0.05


def _outcomes(runs: list[dict]) -> dict[tuple, bool]:
    """(house, target, start, repeat) -> success, over a row's evaluations (results.json ``trials``)."""
    out = {}
    for r in runs:
        for t in r.get("trials") or []:
            out[(t.get("house", 0), t["target"], t["start"], t["seed"])] = bool(t["success"])
    return out


def paired_tests(by_name: dict[str, list[dict]], labels: dict[str, str]) -> list[str]:
    """McNemar's exact test for each pair of PAIRS that both have evaluations, on the trials both ran: a verdict
    per pair, in words."""
    lines = []
    for a, b in PAIRS:
        oa, ob = _outcomes(by_name.get(a, [])), _outcomes(by_name.get(b, []))
        shared = sorted(set(oa) & set(ob))
        if not shared:
            continue
        test = mcnemar_exact([oa[k] for k in shared], [ob[k] for k in shared])
        if test.p_value >= ALPHA:
            verdict = "no difference detected"
        else:
            verdict = f"{labels[a] if test.only_a > test.only_b else labels[b]} succeeds more often"
        lines.append(f"{labels[a]} vs {labels[b]}: {test.only_a} vs {test.only_b} trials won by one only, of "
                     f"{len(shared)} shared, McNemar exact p = {test.p_value:.3g}: {verdict}")
    return lines


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _trials(r: dict) -> int:
    n = r["summary"].get("trials")
    return int(n) if isinstance(n, int | float) else 0


def _protocol_text(r: dict) -> str:
    """How many trials an evaluation ran, of which protocol: ``8 trials (4 targets x 2 starts x 1 repeat)``,
    ``200 trials (5 houses x 4 targets x 2 starts x 5 repeats)``, or ``1 of 40 trials (...)`` when fewer ran than
    its protocol holds."""
    n, p = _trials(r), r["nav"].get("protocol")
    try:
        shape = (int(p.get("houses", 1)), len(p["targets"]), len(p["starts"]), int(p["repeats"]))
    except (AttributeError, KeyError, TypeError, ValueError):
        return _count(n, "trial")   # an evaluation that records no protocol
    planned = shape[0] * shape[1] * shape[2] * shape[3]
    done = _count(n, "trial") if n == planned else f"{n} of {_count(planned, 'trial')}"
    houses = f"{_count(shape[0], 'house')} x " if shape[0] > 1 else ""
    return (f"{done} ({houses}{_count(shape[1], 'target')} x {_count(shape[2], 'start')} x "
            f"{_count(shape[3], 'repeat')})")


def is_nav_results(raw) -> bool:
    """Whether a parsed results.json is a navigation evaluation's."""
    return isinstance(raw, dict) and isinstance(raw.get("nav"), dict) and isinstance(raw.get("summary"), dict)


def find_nav_results(dirs: list[str | os.PathLike]) -> list[dict]:
    """Every navigation results.json under ``dirs`` (a folder or a results.json path each)."""
    found = []
    for d in dirs:
        d = Path(d)
        paths = [d] if d.is_file() else sorted(d.rglob("results.json")) if d.is_dir() else []
        for path in paths:
            try:
                raw = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if is_nav_results(raw):
                found.append({**raw, "_path": str(path)})
    return found


def _value(summary: dict, key: str) -> float | None:
    v = summary.get(key)
    if key == "seconds_per_episode" and isinstance(v, dict):
        v = v.get("episode")
    return None if v is None else float(v)


def _pooled_interval(runs: list[dict]) -> str:
    """``[low, high] over N trials`` of the successes of every evaluation of a row, pooled."""
    trials = sum(_trials(r) for r in runs)
    wins = sum(round(float(r["summary"].get("success") or 0.0) * _trials(r)) for r in runs)
    low, high = wilson_interval(wins, trials)
    return f"[{low:.2f}, {high:.2f}] over {trials}"


def table9(results: list[dict]) -> Table:
    """Table 9 with our numbers (one evaluation per row: ``n`` counts evaluations, not trials) beside the paper's.
    An evaluation with no trial (an empty summary) is no row: it is named in the notes."""
    empty = [r for r in results if _trials(r) < 1]
    results = [r for r in results if _trials(r) >= 1]
    by_name: dict[str, list[dict]] = {}
    for r in results:
        by_name.setdefault(str(r["nav"].get("zoo") or r["nav"].get("name")), []).append(r)
    rows, intervals = [], []
    known = {key for key, _ in ROWS}
    for key, label in ROWS + tuple((k, k) for k in sorted(by_name) if k not in known):
        runs = by_name.get(key, [])
        cells = {c.key: Cell(Stat.of([_value(r["summary"], c.key) for r in runs]),
                             PAPER_TABLE9.get(key) if c.key == "success" and c.paper else None) for c in COLUMNS}
        data = sorted({str((r["nav"].get("run") or {}).get("data")) for r in runs if r["nav"].get("run")})
        scale = sorted({str((r["nav"].get("run") or {}).get("scale")) for r in runs if r["nav"].get("run")})
        rows.append(Row(label, key if key in PAPER_TABLE9 else None, cells, data=", ".join(data) or None,
                        scale=", ".join(scale) or None, runs=tuple(r["_path"] for r in runs if "_path" in r)))
        if runs:
            intervals.append(f"{label}: {_pooled_interval(runs)}")
    # what the numbers are over, as the evaluations recorded it (not the paper's protocol when it was cut)
    ran = list(dict.fromkeys(_protocol_text(r) for r in results))
    t, st, rep = PAPER_PROTOCOL
    paper = f"{t * st * rep} trials ({t} targets x {st} starts x {rep} repeats)"
    over = "; ".join(ran) if ran else "no trials"
    if ran != [paper]:
        over += f"; the paper: {t * st * rep} trials, {t} targets x {st} starts x {rep} repeats"
    caption = ("Object-goal navigation (paper Sec. 4.5, Algorithm 1): success rate over "
               f"{over}. Paper: a real robot "
               "in a real building; ours: the simulated MuJoCo house of ulrzoo.nav with models trained on "
               "data=simworld. The numbers are NOT comparable to the paper's; the difference column only shows the gap.")
    notes = ["SPL: success weighted by path length (Anderson et al. 2018), shortest path to the nearest success "
             "viewpoint. SoftSPL (Datta et al. 2021): SPL with partial credit, (1 - d_T / d_0) in place of success. "
             "success 1 m: Habitat's ObjectNav rule (the robot said found within 1 m of an instance). final dist.: "
             "geodesic distance left to the nearest success viewpoint.",
             "temp. consistency: share of pixels whose true class is unchanged between consecutive "
             "frames whose prediction is unchanged too (1.0 for the oracle).",
             "s/episode: render + model + planning + world setup, mean over the trials.",
             "trials: the trials each row's numbers are over (mean over its evaluations)."]
    if intervals:
        notes.append("success, 95% Wilson interval over each row's trials pooled (with 40 trials about +-0.15 "
                     "wide, so closer rows are not told apart): " + "; ".join(intervals) + ".")
    labels = {key: label for key, label in ROWS}
    tests = paired_tests(by_name, labels)
    if tests:
        notes.append("paired tests on the same trials (the paper's comparisons): " + "; ".join(tests) + ".")
    if empty:
        notes.append(f"left out, no trial ran: {', '.join(str(r.get('_path') or r['nav'].get('name')) for r in empty)}")
    return Table("table9", "Table 9: object-goal navigation", COLUMNS, rows, caption, notes)


def nav_tables(dirs: list[str | os.PathLike]) -> list[Table]:
    """[Table 9] when ``dirs`` hold navigation evaluations, else []."""
    results = find_nav_results(dirs)
    return [table9(results)] if results else []
