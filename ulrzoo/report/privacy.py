"""The privacy tables (paper Tables 1, 7, 10, the attack rows and the readers' calibration) from the
``privacy`` blocks that ``ulrzoo privacy`` writes, each cell beside the paper's number.

A privacy evaluation folder holds a results.json with a ``privacy`` block (rows of raw / sr / attack views,
P-non per evaluator and category) and no ``run`` key; :func:`is_privacy_results` tells it from a run's.
Its SR rows name the run folder of their model, which is how Table 8's P-non column reaches a run
(``collect.run_p_non``): the readability-aware VLM P-non when it was measured (the paper's choice), else
the offline readers' P-non, and the table says which.
"""

from __future__ import annotations

from ulrzoo.report.collect import PrivacyResult, Stat, display_path
from ulrzoo.report.tables import Cell, Column, Row, Table

CATEGORIES = ("all", "face", "debit_card", "passport", "private_chat")
CATEGORY_HEADERS = {"all": "whole", "face": "face", "debit_card": "card", "passport": "passport",
                    "private_chat": "chat"}
EVALUATOR_LABELS = {"vlm/original": "VLM, original prompt", "vlm/readability": "VLM, readability-aware prompt",
                    "ocr": "OCR (rapidocr, ground truth)", "face": "face detector (Haar, ground truth)",
                    "offline": "offline readers (OCR or face)"}
RULE_ORDER = ("ocr", "face", "vlm")   # the built-in evaluators' rules first; any other evaluator's after them
PAPER_EVALUATOR = {"vlm/original": "original", "vlm/readability": "readability"}

# The paper's numbers (reference: paper Tables 1, 7, 10), P-non by prompt.
PAPER_TABLE1 = {"original": {384: .0615, 32: .4231, 16: .4769, 8: .6615},
                "readability": {384: .2692, 32: .6615, 16: 1.0, 8: 1.0}}
PAPER_TABLE7 = {"original": {32: .2185, 16: .6114, 8: .6822}, "readability": {32: .4876, 16: 1.0, 8: 1.0}}
PAPER_TABLE10 = {
    "original": {384: (.0615, .0000, .0714, .0000, .2222), 32: (.4231, .0698, .3571, .5313, .9259),
                 16: (.4769, .3721, .3571, .5625, .6667), 8: (.6615, .2093, .7143, .9375, 1.0)},
    "readability": {384: (.2692, .1163, .4286, .3750, .2222), 32: (.6615, .5166, .5357, .6875, 1.0),
                    16: (1.0,) * 5, 8: (1.0,) * 5},
}


def _stat(p: dict | None) -> Stat | None:
    if not p or p.get("p_non") is None:
        return None
    return Stat(mean=float(p["p_non"]), std=None, n=int(p["n"]))


def _rows_of(result: PrivacyResult, source: str) -> list[dict]:
    return [r for r in result.block["rows"] if r.get("source") == source]


def _evaluators(results: list[PrivacyResult], with_paper: bool = True) -> list[str]:
    """The evaluators measured, plus (``with_paper``) the paper's two VLM prompts, so its numbers always show."""
    seen = {name for res in results for r in res.block["rows"] for name in r["p_non"]}
    if with_paper:
        seen |= set(PAPER_EVALUATOR)
    return [n for n in EVALUATOR_LABELS if n in seen] + sorted(seen - set(EVALUATOR_LABELS))


def _res_columns(resolutions) -> tuple[Column, ...]:
    return tuple(Column(f"r{r}", f"{r}px") for r in resolutions)


def _suffix(results: list[PrivacyResult], res: PrivacyResult) -> str:
    return f" [{res.label}]" if len(results) > 1 else ""


def _calibration_note(results: list[PrivacyResult]) -> list[str]:
    notes = []
    for res in results:
        for name, c in (res.block.get("calibration") or {}).items():
            if name.startswith("vlm/") or c.get("recall_384") is None:
                continue
            recall = c["recall_384"]
            line = f"{EVALUATOR_LABELS.get(name, name)}: recall {recall:.3f} at 384 (n={c['n']}){_suffix(results, res)}"
            if recall < 0.8:
                line += " -- it misses secrets at full resolution, so its P-non at low resolution means little"
            notes.append(line)
    return ["Calibration: " + "; ".join(notes)] if notes else []


def _rules(results: list[PrivacyResult]) -> list[str]:
    if not results:
        return ["No privacy evaluation found: run `ulrzoo privacy` and pass its folder to the report."]
    b = results[0].block
    rules = b.get("rules", {})
    used = {v for r in b["rows"] for v in r["p_non"]}
    # every evaluator's rule whose verdicts are in the table (a plug-in evaluator's too: its name, or name/...)
    names = [*RULE_ORDER, *(k for k in rules if k not in RULE_ORDER and k != "offline")]
    lines = [f"Leak rule, {k}: {rules[k]}" for k in names if k in rules
             and any(u == k or u.startswith(k + "/") for u in used)]
    lines.append(f"Low-resolution views are shown {b.get('show')}-upsampled to 384 (the paper does not say how)."
                 if b.get("show") != "as_is" else "Low-resolution views are shown as they are.")
    lines.append("P-non = share of images NOT judged private (1 - privacy rate); each reader is scored only on the "
                 "images it applies to (n per cell).")
    return lines


def _caption(title: str, results: list[PrivacyResult], paper: str) -> str:
    ours = "; ".join(f"{r.label} at {display_path(r.folder)}" for r in results) or "no privacy evaluation yet"
    return (f"{title}. Ours: {ours}. Paper: {paper} The offline readers are not the paper's VLM: their rows have "
            "no paper value, and our synthetic set is not the paper's 130 photographs.")


def _with_raw(results: list[PrivacyResult]) -> list[PrivacyResult]:
    return [res for res in results if _rows_of(res, "raw")]


def table1(results: list[PrivacyResult]) -> Table:
    """P-non of the raw images per evaluator (prompt) x resolution."""
    results = _with_raw(results)
    resolutions = sorted({r["resolution"] for res in results for r in _rows_of(res, "raw")}, reverse=True) \
        or [384, 32, 16, 8]
    rows = []
    for name in _evaluators(results):
        paper = PAPER_TABLE1.get(PAPER_EVALUATOR.get(name, ""), {})
        for res in results or [None]:
            found = {r["resolution"]: r["p_non"].get(name) for r in _rows_of(res, "raw")} if res else {}
            cells = {f"r{k}": Cell(_stat((found.get(k) or {}).get("all")), paper.get(k)) for k in resolutions}
            rows.append(Row(label=EVALUATOR_LABELS.get(name, name) + (_suffix(results, res) if res else ""),
                            entry=None, cells=cells, data=res.label if res else None))
    title = "Table 1: P-non of raw images by evaluator and resolution"
    return Table("table1", title, _res_columns(resolutions), rows,
                 _caption(title, results, "its 130-image privacy set, GPT-4o-class VLM, two prompts."),
                 _rules(results) + _calibration_note(results))


def _by_set(results: list[PrivacyResult]) -> dict[str, list[PrivacyResult]]:
    """Evaluations of the same set (data and size), so rows measured in separate runs of the evaluation
    (e.g. each model as it finished) share one table row."""
    groups: dict[str, list[PrivacyResult]] = {}
    for res in results:
        groups.setdefault(res.label, []).append(res)
    return groups


def _model_lines(group: list[PrivacyResult], source: str) -> list[tuple[dict, str]]:
    """The table lines of one set: {resolution: row} each, and the models they show when one line cannot hold
    them all. Models at different resolutions share a line (Ours-8/16/32); two models at one resolution (two
    seeds, two runs named alike) get a line each, named by their rows' labels. The same model evaluated again
    counts once (its latest row)."""
    by_res: dict[int, dict] = {}
    for res in group:
        for r in _rows_of(res, source):
            by_res.setdefault(r["resolution"], {})[r.get("model_dir") or r.get("model") or r["key"]] = r
    depth = max((len(v) for v in by_res.values()), default=1)
    lines = [{k: list(v.values())[i] for k, v in by_res.items() if i < len(v)} for i in range(depth)]
    if depth == 1:
        return [(lines[0], "")]

    def label(r: dict) -> str:
        return r.get("label") or r["key"].partition("[")[2].rstrip("]")
    return [(found, ", ".join(dict.fromkeys(label(r) for _, r in sorted(found.items())))) for found in lines]


def _model_table(results: list[PrivacyResult], source: str, name: str, title: str, paper_numbers: dict,
                 paper_text: str) -> Table:
    resolutions = sorted({r["resolution"] for res in results for r in _rows_of(res, source)}, reverse=True) \
        or [32, 16, 8]
    groups = _by_set(results)
    rows = []
    for ev in _evaluators(results, with_paper=bool(paper_numbers)):
        paper = paper_numbers.get(PAPER_EVALUATOR.get(ev, ""), {})
        for label, group in (groups.items() if groups else [(None, [])]):
            for found, models in _model_lines(group, source):
                if group and not found:
                    continue
                if not any(ev in r["p_non"] for r in found.values()) and not paper:
                    continue
                cells = {f"r{k}": Cell(_stat((found[k]["p_non"].get(ev) or {}).get("all")) if k in found else None,
                                       paper.get(k)) for k in resolutions}
                runs = tuple(found[k].get("model") or "" for k in sorted(found))
                suffix = (f" [{label}]" if len(groups) > 1 else "") + (f" ({models})" if models else "")
                rows.append(Row(label=EVALUATOR_LABELS.get(ev, ev) + suffix, entry=None, cells=cells, data=label,
                                runs=runs))
    cols = tuple(Column(f"r{r}", f"from {r}px") for r in resolutions)
    notes = _rules(results)
    models = sorted({f"{r['resolution']}px: {r.get('model')}" for res in results for r in _rows_of(res, source)})
    if models:
        notes.append("Models: " + ", ".join(models) + ". Each model's output is resized to 384 when it is "
                     "smaller (quick-scale runs super-resolve to 64 px, which alone caps what can be read).")
    return Table(name, title, cols, rows, _caption(title, results, paper_text), notes + _calibration_note(results))


def table7(results: list[PrivacyResult]) -> Table:
    return _model_table(results, "sr", "table7", "Table 7: P-non of the SR images (384) by input resolution",
                        PAPER_TABLE7, "the SR outputs of its Ours-8/16/32 on its privacy set.")


def table_attack(results: list[PrivacyResult]) -> Table:
    return _model_table(results, "attack", "privacy_attack",
                        "Beyond the paper: P-non under a reconstruction attack by input resolution", {},
                        "none (the paper has no attacker).")


def table10(results: list[PrivacyResult]) -> Table:
    """P-non per category of the raw images, a row per evaluator x resolution."""
    results = _with_raw(results)
    cols = tuple(Column(c, CATEGORY_HEADERS[c]) for c in CATEGORIES)
    rows = []
    evaluators = _evaluators(results)
    for res in results or [None]:
        raw = sorted(_rows_of(res, "raw"), key=lambda r: -r["resolution"]) if res else \
            [{"resolution": k, "p_non": {}} for k in (384, 32, 16, 8)]
        for ev in evaluators:
            paper = PAPER_TABLE10.get(PAPER_EVALUATOR.get(ev, ""), {})
            for r in raw:
                numbers = paper.get(r["resolution"]) or (None,) * len(CATEGORIES)
                per = r["p_non"].get(ev) or {}
                cells = {c: Cell(_stat(per.get(c)), p) for c, p in zip(CATEGORIES, numbers)}
                rows.append(Row(label=f"{EVALUATOR_LABELS.get(ev, ev)} @ {r['resolution']}px"
                                + (_suffix(results, res) if res else ""), entry=None, cells=cells))
    title = "Table 10: P-non of raw images per category"
    return Table("table10", title, cols, rows, _caption(title, results, "its 130-image set, per category."),
                 _rules(results) + _calibration_note(results))


def table_calibration(results: list[PrivacyResult]) -> Table:
    results = _with_raw(results)
    cols = (Column("recall_384", "recall at 384", diff=False),)
    rows = []
    for res in results:
        for name, c in (res.block.get("calibration") or {}).items():
            stat = None if c.get("recall_384") is None else Stat(float(c["recall_384"]), None, int(c["n"]))
            rows.append(Row(label=EVALUATOR_LABELS.get(name, name) + _suffix(results, res), entry=None,
                            cells={"recall_384": Cell(stat, None)}))
    title = "Privacy evaluators' calibration: share of images judged private at full resolution"
    return Table("privacy_calibration", title, cols, rows,
                 f"{title}. Every image of the set holds a private item, so this is each evaluator's recall; a "
                 "reader that cannot read the secrets at 384 says nothing about 16.", [])


def privacy_tables(results: list[PrivacyResult]) -> list[Table]:
    return [table1(results), table7(results), table10(results), table_attack(results), table_calibration(results)]
