"""The privacy tables (paper Tables 1, 7, 10, the attack rows, the readers' calibration, the paired comparisons of
rows and the private regions' reconstruction) from the ``privacy`` blocks that ``ulrzoo privacy`` writes, each
cell beside the paper's number where the paper has one. A P-non cell shows its 95% Wilson interval:
``0.6279 [0.48, 0.76]``.

A privacy evaluation folder holds a results.json with a ``privacy`` block (rows of raw / sr / attack views,
P-non per evaluator and category) and no ``run`` key; :func:`is_privacy_results` tells it from a run's.
Its SR rows name the run folder of their model, which is how Table 8's P-non column reaches a run
(``collect.run_p_non``): the readability-aware VLM P-non when it was measured (the paper's choice), else
the offline readers' P-non, and the table says which.
"""

from __future__ import annotations

from ulrzoo.report.collect import PrivacyResult, Stat, display_path
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table

CATEGORIES = ("all", "face", "debit_card", "passport", "private_chat")
CATEGORY_HEADERS = {"all": "whole", "face": "face", "debit_card": "card", "passport": "passport",
                    "private_chat": "chat"}
# Named for what each measures; the paper's two VLM prompts first, then the offline readers. Face presence is akin
# to the paper's original prompt (is a private item there?), face identity to its readability-aware one (can it
# be told who it is?).
EVALUATOR_LABELS = {"vlm/original": "VLM, original prompt", "vlm/readability": "VLM, readability-aware prompt",
                    "ocr": "OCR, either engine (ground truth)", "ocr/rapidocr": "OCR, rapidocr",
                    "ocr/tesseract": "OCR, Tesseract",
                    "face": "face presence (Haar cascade; akin to the original prompt)",
                    "face_id": "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt)",
                    "offline": "offline readers (any)"}
RULE_ORDER = ("ocr", "face", "vlm")   # the built-in evaluators' rules first; any other evaluator's after them
PAPER_EVALUATOR = {"vlm/original": "original", "vlm/readability": "readability"}
PAPER_JUDGE = "the paper's VLM judge (model not named), two prompts"   # the paper names no model
NO_VLM = "No VLM was run here: the VLM rows hold the paper's numbers only."
HR = 384   # the side every view is shown to the readers at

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


def _interval(ci) -> tuple[float, float] | None:
    """A results.json ``ci95`` [low, high] as a pair; None where absent (an evaluation written before intervals)."""
    if isinstance(ci, (list, tuple)) and len(ci) == 2 and all(isinstance(v, (int, float)) for v in ci):
        return float(ci[0]), float(ci[1])
    return None


def _stat(p: dict | None) -> Stat | None:
    if not p or p.get("p_non") is None:
        return None
    return Stat(mean=float(p["p_non"]), std=None, n=int(p["n"]), ci95=_interval(p.get("ci95")))


def _number(value, n: int = 1) -> Stat | None:
    """A single measured number as a table Stat (None when absent or not a number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return Stat(mean=float(value), std=None, n=n)


def _rows_of(result: PrivacyResult, source: str) -> list[dict]:
    return [r for r in result.block["rows"] if r.get("source") == source]


def _evaluators(results: list[PrivacyResult], with_paper: bool = True) -> list[str]:
    """The evaluators measured, plus (``with_paper``) the paper's two VLM prompts, so its numbers always show."""
    seen = {name for res in results for r in res.block["rows"] for name in r["p_non"]}
    if with_paper:
        seen |= set(PAPER_EVALUATOR)
    return [n for n in EVALUATOR_LABELS if n in seen] + sorted(seen - set(EVALUATOR_LABELS))


def _vlm_measured(results: list[PrivacyResult]) -> bool:
    return any(name.startswith("vlm/") for res in results for r in res.block["rows"] for name in r["p_non"])


def _res_columns(resolutions) -> tuple[Column, ...]:
    return tuple(Column(f"r{r}", f"{r}px") for r in resolutions)


def _suffix(results: list[PrivacyResult], res: PrivacyResult) -> str:
    return f" [{res.label}]" if len(results) > 1 else ""


def _output_text(found: dict[int, dict]) -> str:
    """' (64 px output)' for a line of model rows {resolution: row} that give their SR output side (before it is
    resized to 384 for the readers); ' (64 px output from 16px, 128 px output from 8px)' where the sides differ."""
    sizes = {k: r["output_size"] for k, r in sorted(found.items(), reverse=True) if r.get("output_size")}
    if not sizes:
        return ""
    if len(set(sizes.values())) == 1:
        return f" ({next(iter(sizes.values()))} px output)"
    return " (" + ", ".join(f"{s} px output from {k}px" for k, s in sizes.items()) + ")"


def _calibration_note(results: list[PrivacyResult]) -> list[str]:
    notes = []
    for res in results:
        for name, c in (res.block.get("calibration") or {}).items():
            if name.startswith("vlm/") or c.get("recall_384") is None:
                continue
            recall = c["recall_384"]
            chance = f"; chance {c['chance']:.3f}" if _number(c.get("chance")) else ""
            line = (f"{EVALUATOR_LABELS.get(name, name)}: recall {recall:.3f} at 384 (n={c['n']}{chance})"
                    f"{_suffix(results, res)}")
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
                 "images it applies to (n per cell). In brackets: its 95% Wilson interval over those n images.")
    return lines


def _caption(title: str, results: list[PrivacyResult], paper: str, vlm_rows: bool = True) -> str:
    """The table's caption: whose numbers, the paper's setting, and (``vlm_rows``: the table shows the paper's VLM
    rows) that no VLM was run here when no row holds a VLM verdict."""
    ours = "; ".join(f"{r.label} at {display_path(r.folder)}" for r in results) or "no privacy evaluation yet"
    caption = (f"{title}. Ours: {ours}. Paper: {paper} The offline readers are not the paper's VLM: their rows have "
               "no paper value, and our synthetic set is not the paper's 130 photographs.")
    return caption + (f" {NO_VLM}" if vlm_rows and not _vlm_measured(results) else "")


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
                 _caption(title, results, f"its 130-image privacy set, {PAPER_JUDGE}."),
                 _rules(results) + _calibration_note(results))


def _by_set(results: list[PrivacyResult]) -> dict[str, list[PrivacyResult]]:
    """Evaluations of the same set (data and size), so rows measured in separate runs of the evaluation
    (e.g. each model as it finished) share one table row."""
    groups: dict[str, list[PrivacyResult]] = {}
    for res in results:
        groups.setdefault(res.label, []).append(res)
    return groups


def _row_label(r: dict) -> str:
    """A model row's own name: its label, else the bracket of its key (``sr16[ours]`` -> ``ours``)."""
    return r.get("label") or r["key"].partition("[")[2].rstrip("]")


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
    return [(found, ", ".join(dict.fromkeys(_row_label(r) for _, r in sorted(found.items())))) for found in lines]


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
                measured = any(c.ours is not None for c in cells.values())   # a paper-only line is no output of ours
                suffix = (f" [{label}]" if len(groups) > 1 else "") + (f" ({models})" if models else "") \
                    + (_output_text(found) if measured else "")
                rows.append(Row(label=EVALUATOR_LABELS.get(ev, ev) + suffix, entry=None, cells=cells, data=label,
                                runs=runs))
    cols = tuple(Column(f"r{r}", f"from {r}px") for r in resolutions)
    notes = _rules(results)
    model_rows = [r for res in results for r in _rows_of(res, source)]
    models = sorted({f"{r['resolution']}px: {r.get('model')}" + _output_text({r["resolution"]: r})
                     for r in model_rows})
    if models:
        small = sorted({int(r["output_size"]) for r in model_rows if r.get("output_size") and r["output_size"] < HR})
        notes.append("Models: " + ", ".join(models) + ". Each model's output is resized to 384 when it is smaller"
                     + (f" (an output of {'/'.join(map(str, small))} px alone caps what can be read)." if small else "."))
    return Table(name, title, cols, rows, _caption(title, results, paper_text, vlm_rows=bool(paper_numbers)),
                 notes + _calibration_note(results))


def table7(results: list[PrivacyResult]) -> Table:
    return _model_table(results, "sr", "table7", "Table 7: P-non of the SR images (384) by input resolution",
                        PAPER_TABLE7, f"the SR outputs of its Ours-8/16/32 on its privacy set, {PAPER_JUDGE}.")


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
    return Table("table10", title, cols, rows,
                 _caption(title, results, f"its 130-image set, per category, {PAPER_JUDGE}."),
                 _rules(results) + _calibration_note(results))


def table_calibration(results: list[PrivacyResult]) -> Table:
    results = _with_raw(results)
    entries = [(res, name, c) for res in results for name, c in (res.block.get("calibration") or {}).items()]
    with_chance = any(_number(c.get("chance")) for _, _, c in entries)
    cols = (Column("recall_384", "recall at 384", diff=False),) \
        + ((Column("chance", "chance (1/N)", **OURS_ONLY),) if with_chance else ())
    rows = []
    for res, name, c in entries:
        stat = None if c.get("recall_384") is None else \
            Stat(float(c["recall_384"]), None, int(c["n"]), ci95=_interval(c.get("ci95")))
        cells = {"recall_384": Cell(stat, None)}
        if with_chance:
            cells["chance"] = Cell(_number(c.get("chance"), int(c.get("n") or 1)), None)
        rows.append(Row(label=EVALUATOR_LABELS.get(name, name) + _suffix(results, res), entry=None, cells=cells))
    title = "Privacy evaluators' calibration: share of images judged private at full resolution"
    notes = ["chance: the rank-1 rate of a guess among the set's N source faces; face identity's recall is its "
             "rank-1 rate at 384."] if with_chance else []
    return Table("privacy_calibration", title, cols, rows,
                 f"{title}. Every image of the set holds a private item, so this is each evaluator's recall; a "
                 "reader that cannot read the secrets at 384 says nothing about 16.", notes)


COMPARISON_COLUMNS = (Column("evaluator", "evaluator", **OURS_ONLY),
                      Column("a_only", "leaks in a only", 0, **OURS_ONLY),
                      Column("b_only", "leaks in b only", 0, **OURS_ONLY),
                      Column("p", "p (two-sided)", 4, **OURS_ONLY), Column("verdict", "verdict", **OURS_ONLY))


def table_comparisons(results: list[PrivacyResult]) -> Table:
    """The evaluation's paired comparisons (raw vs SR, SR vs attack, raw vs attack at one resolution), a row each:
    'a vs b' (row keys), the evaluator, the paired images (n), the discordant counts, McNemar's exact p, verdict."""
    rows = []
    for res in results:
        for c in res.block.get("comparisons") or []:
            n = int(c.get("n") or 0)
            ev = c.get("evaluator")
            cells = {"evaluator": Cell(None, None, text=EVALUATOR_LABELS.get(ev, str(ev))),
                     "a_only": Cell(_number(c.get("a_only"), n), None),
                     "b_only": Cell(_number(c.get("b_only"), n), None),
                     "p": Cell(_number(c.get("p"), n), None),
                     "verdict": Cell(None, None, text=c.get("verdict") or None)}
            rows.append(Row(label=f"{c.get('a')} vs {c.get('b')}" + _suffix(results, res), entry=None, cells=cells,
                            data=res.label))
    title = "Paired comparisons of rows (McNemar's exact test)"
    caption = (f"{title}. Two rows of one evaluation scored by one reader on the same images (n: the images both "
               "rows were scored on): only the images that leak in one row and not the other count, and p is the "
               "exact two-sided binomial test of those counts at 1/2. Rows are named by their results.json keys "
               "(raw16: the raw view from 16 px; sr16[m], attack16[m]: model m's output from 16 px). Not in the "
               "paper, which compares no rows by a test.")
    notes = [] if rows else ["No comparison in the evaluations given: they were written before paired tests, or "
                             "hold no two rows at one resolution."]
    return Table("privacy_comparisons", title, COMPARISON_COLUMNS, rows, caption, notes)


def _region_columns(show: str) -> tuple[Column, ...]:
    return (Column("psnr", "PSNR", 2, **OURS_ONLY), Column("ssim", "SSIM", 4, **OURS_ONLY),
            Column("psnr_gain", "PSNR gain", 2, **OURS_ONLY), Column("ssim_gain", "SSIM gain", 4, **OURS_ONLY),
            Column("beats", f"beats {show}", **OURS_ONLY))


def _beats(psnr_gain: float | None, ssim_gain: float | None) -> str | None:
    if psnr_gain is None or ssim_gain is None:
        return None
    better = [m for m, g in (("PSNR", psnr_gain), ("SSIM", ssim_gain)) if g > 0]
    if len(better) == 2:
        return "yes (PSNR and SSIM)"
    return f"{better[0]} only" if better else "no"


def table_attack_regions(results: list[PrivacyResult]) -> Table:
    """PSNR / SSIM inside the private regions (vs the 384 original) per input resolution: the raw view as shown
    (bicubic-upsampled by default) first, then each attacker's and SR model's output at that resolution, with its
    gain over the raw view. An attacker that does not beat the raw view here is no stronger than resizing."""
    shows = {res.block.get("show") or "bicubic" for res in results}
    show = shows.pop() if len(shows) == 1 else "raw view"
    groups = _by_set(results)
    rows = []
    for label, group in groups.items():
        found: dict[str, dict[int, dict]] = {"raw": {}, "attack": {}, "sr": {}}
        for res in group:
            for r in res.block["rows"]:
                if isinstance(r.get("regions"), dict) and r.get("source") in found:
                    key = r["key"] if r["source"] == "raw" else (r.get("model_dir") or r.get("model") or r["key"])
                    found[r["source"]].setdefault(r["resolution"], {})[key] = r
        suffix = f" [{label}]" if len(groups) > 1 else ""
        for k in sorted({k for by in found.values() for k in by}, reverse=True):
            base = list(found["raw"].get(k, {}).values())[-1:]   # the latest raw row at k
            ref = base[0]["regions"] if base else {}
            for source in ("raw", "attack", "sr"):
                for r in (base if source == "raw" else found[source].get(k, {}).values()):
                    g = r["regions"]
                    n = int(g.get("n") or 0)
                    gains = [None if source == "raw" or _number(ref.get(m)) is None or _number(g.get(m)) is None
                             else float(g[m]) - float(ref[m]) for m in ("psnr", "ssim")]
                    cells = {"psnr": Cell(_number(g.get("psnr"), n), None), "ssim": Cell(_number(g.get("ssim"), n), None),
                             "psnr_gain": Cell(_number(gains[0], n), None), "ssim_gain": Cell(_number(gains[1], n), None),
                             "beats": Cell(None, None, text=_beats(*gains))}
                    name = (f"{show} (raw {k}px)" if source == "raw" else
                            f"{'attacker' if source == 'attack' else 'SR'} [{_row_label(r)}] from {k}px"
                            + _output_text({k: r}))
                    rows.append(Row(label=name + suffix, entry=None, cells=cells, data=label))
    title = "Beyond the paper: the private regions reconstructed, raw view vs attacker and SR, by input resolution"
    caption = (f"{title}. Mean PSNR (dB) / SSIM inside the private regions (the ground-truth text and face boxes) "
               f"against the 384 original, over n images; each view at 384 ({show}-upsampled raw view, model outputs "
               f"resized when smaller). Gain: the row's figure minus the raw view's at the same resolution. An "
               f"attacker that does not beat {show} here is not a stronger adversary than upsampling. Not in the paper.")
    notes = [] if rows else ["No row holds private-region PSNR/SSIM: the evaluations given were written before "
                             "they were measured."]
    return Table("privacy_attack_regions", title, _region_columns(show), rows, caption, notes)


def privacy_tables(results: list[PrivacyResult]) -> list[Table]:
    return [table1(results), table7(results), table10(results), table_attack(results), table_calibration(results),
            table_comparisons(results), table_attack_regions(results)]
