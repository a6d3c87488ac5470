"""``ulrzoo privacy data=privacy_synthetic evaluator=ocr,face [ckpt=RUN ...] [attack=RUN ...] [out=DIR]``

Scores a privacy set raw at 384/32/16/8 and, for each ``ckpt=`` (repeatable), that model's SR output from
its own resolution (``attack=`` the same for attack models: the "P-non under attack" rows), with the chosen
evaluators; prints the P-non table and writes a ``privacy`` block into ``OUT/results.json`` (other blocks
of an existing file are kept). The last line is ``results: <path>``.

The settings are Hydra config, ``ulrzoo/conf/privacy/`` (``privacy.yaml``; ``data/<set>.yaml``;
``evaluator/<name>.yaml`` at ``evaluator.<name>``), listed below with their defaults. ``evaluator=`` takes any
subset of the registered evaluators (``ulrzoo.privacy.evaluators``), comma-separated; list keys take ``a,b``;
``ckpt=`` and ``attack=`` repeat. An unknown key is refused with the nearest ones.
"""

from __future__ import annotations

import io
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from ulrzoo.cli.args import run_main
from ulrzoo.config.validation import unwritable_on_trial
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.core.io import CorruptFileError, atomic_write_bytes, atomic_write_json, folder_lock
from ulrzoo.data.folder import FolderDataError
from ulrzoo.data.labels import LabelValueError
from ulrzoo.privacy import evaluate, evaluators, score, settings
from ulrzoo.privacy.folder import PrivacyFolder
from ulrzoo.privacy.synthetic import PrivacySynthetic
from ulrzoo.privacy.vlm import VLMError

log = logging.getLogger(__name__)

REPEATABLE = settings.PRIVACY.repeatable


def parse_args(argv: list[str]) -> dict:
    """key=value arguments -> settings (conf/privacy/, ``ckpt``/``attack`` collect lists); unknown keys are an
    error naming the nearest ones. ``data`` is the chosen set's name, its settings under ``data_settings``."""
    args, choices = settings.compose_args(settings.PRIVACY, argv)
    args["data_settings"], args["data"] = args.pop("data"), choices["data"]
    if args["show"] not in evaluate.SHOW_MODES:
        raise ConfigError(f"show={args['show']}: expected one of {', '.join(evaluate.SHOW_MODES)}")
    shown = ",".join(map(str, settings.as_list(args["resolutions"])))
    try:
        args["resolutions"] = [_integer(r) for r in settings.as_list(args["resolutions"])]
    except (TypeError, ValueError):
        raise ConfigError(f"resolutions={shown}: expected integers, e.g. 384,32,16,8") from None
    bad = [r for r in args["resolutions"] if not 1 <= r <= evaluate.SIZE]
    if bad:
        raise ConfigError(f"resolutions={shown}: each must be a side from 1 to {evaluate.SIZE} (the set's full "
                          "resolution), e.g. 384,32,16,8")
    twice = sorted({r for r in args["resolutions"] if args["resolutions"].count(r) > 1})
    if twice:
        raise ConfigError(f"resolutions={shown}: {', '.join(map(str, twice))} given twice; give each once")
    args["evaluators"] = [str(n) for n in settings.as_list(args["evaluators"]) if n]
    default_names, _ = settings.defaults(settings.PRIVACY)
    classes = {n: evaluators.find(n, args["evaluator"].get(n)) for n in args["evaluators"]}
    if not classes or any(c is None for c in classes.values()):
        raise ConfigError(f"evaluator={','.join(args['evaluators'])}: choose from "
                          f"{', '.join(evaluators.available(args['evaluator'], default_names['evaluators']))} "
                          "(comma-separated)")
    return args


def _integer(value) -> int:
    """An integer setting: 8 or "8", not 8.5, true or "abc" (ValueError)."""
    if isinstance(value, bool) or value is None:
        raise ValueError(value)
    number = float(value)
    if not number.is_integer():
        raise ValueError(value)
    return int(number)


def load_set(args: dict):
    data = args["data_settings"]
    if args["data"] == "privacy_folder":
        if not data.get("root"):
            raise ConfigError("data=privacy_folder needs data.root=DIR (one subfolder per category)")
        return PrivacyFolder(data["root"], label_map=data["label_map"])
    num = data.get("num")
    if num is not None:
        try:
            num = _integer(num)
        except (TypeError, ValueError):
            num = -1
        if num < 1:
            raise ConfigError(f"data.num={data.get('num')}: expected a positive number of images (default: the "
                              "paper's 130)")
    return PrivacySynthetic(split=data["split"], num=num)


def output_folder(args: dict) -> tuple[Path, str]:
    """OUT (``out=``, else ``<paths.output_dir>/privacy/<data>`` as runs resolve theirs) and the setting that
    moves it, for messages."""
    if args.get("out"):
        return Path(args["out"]), "out"
    root = (args.get("paths") or {}).get("output_dir") or "outputs"
    return Path(root) / "privacy" / args["data"], "out (or paths.output_dir / $ULRZOO_OUTPUT)"


def writable_output(out: Path, setting: str) -> Path:
    """Make OUT and prove it writable before any work, or one ConfigError naming it (a read-only folder found
    after the models and evaluators ran would lose all of it)."""
    why = unwritable_on_trial(out)
    if why is None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            why = err.strerror or type(err).__name__
    if why:
        raise ConfigError(f"{setting}={out}: cannot write there ({why}); choose another {setting.split()[0]}= or "
                          "make it writable")
    return out


def model_paths(args: dict) -> dict[str, Path]:
    """Each ``ckpt=`` / ``attack=`` as the model it names (a folder, or a file other than a folder's
    weights.pt), resolved; the same model given twice is refused."""
    seen: dict[Path, str] = {}
    for key in REPEATABLE:
        for c in args[key]:
            p = Path(c).resolve()
            if p.is_file() and p.name == "weights.pt":
                p = p.parent
            if p in seen:
                raise ConfigError(f"{seen[p]} and {key}={c} name the same model ({p}); give it once")
            seen[p] = f"{key}={c}"
    return {name: p for p, name in seen.items()}


def unique_keys(entries: list[dict], paths: dict[str, Path]) -> None:
    """Rename rows whose keys collide (two models named alike, e.g. ``.../seed0/<tag>`` and ``.../seed1/<tag>``)
    to the shortest common number of trailing path parts that tells them apart: ``sr16[seed0/tag]``."""
    by_key: dict[str, list[dict]] = {}
    for e in entries:
        by_key.setdefault(e["key"], []).append(e)
    taken = {k for k, group in by_key.items() if len(group) == 1}
    for key, group in by_key.items():
        if len(group) < 2:
            continue
        parts = [paths[e["arg"]].parts for e in group]
        for k in range(1, max(map(len, parts)) + 1):
            labels = ["/".join(p[-k:]) for p in parts]
            keys = [f"{e['source']}{e['resolution']}[{label}]" for e, label in zip(group, labels)]
            if len(set(keys)) == len(keys) and not taken & set(keys):
                break
        for e, label, new in zip(group, labels, keys):
            e["key"], e["label"] = new, label
        taken |= set(keys)


def build_panel(args: dict, out: Path) -> evaluators.Panel:
    """The chosen evaluators (``evaluator=``), each built from its ``evaluator.<name>.*`` settings."""
    default_names, _ = settings.defaults(settings.PRIVACY)
    return evaluators.Panel(evaluators.build(args["evaluators"], args["evaluator"], out, default_names["evaluators"]))


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def _interval(ci: list[float] | None) -> str:
    return "" if not ci else f" [{ci[0]:.2f}, {ci[1]:.2f}]"


def format_table(rows: list[dict]) -> str:
    """Row x evaluator, P-non [its 95% Wilson interval] for the whole set and per category."""
    lines = []
    for r in rows:
        for name, t in r["p_non"].items():
            cells = "  ".join(f"{c} {_fmt(v['p_non'])}{_interval(v.get('ci95'))} (n={v['n']})" for c, v in t.items()
                              if isinstance(v, dict) and v["n"])
            lines.append(f"{r['key']:<28} {name:<18} {cells}")
    return "\n".join(lines)


def answer_counts(per_image: dict) -> dict[str, dict]:
    """Per evaluator that answers in words (a verdict with ``parsed``: the VLM): answers, invalid ones, an
    example of an invalid one."""
    counts: dict[str, dict] = {}
    for verdicts in per_image.values():
        for v in verdicts:
            for key, verdict in v.items():
                if isinstance(verdict, dict) and "parsed" in verdict:
                    c = counts.setdefault(key.split("/", 1)[0], {"answers": 0, "invalid": 0, "example": None})
                    c["answers"] += 1
                    if verdict["parsed"] == "invalid":
                        c["invalid"] += 1
                        if c["example"] is None:
                            c["example"] = str(verdict.get("answer", ""))[:60]
    return counts


def check_answers(per_image: dict, args: dict) -> None:
    """Say how many answers were invalid; none valid at all is an error (exit 1): nothing is written."""
    for name, c in answer_counts(per_image).items():
        if not c["invalid"]:
            continue
        example = "an empty answer" if not c["example"] else f"e.g. {c['example']!r}"
        model = (args["evaluator"].get(name) or {}).get("model")
        if c["invalid"] == c["answers"]:
            raise VLMError(f"evaluator={name}: all {c['answers']} answers were invalid (neither yes nor no; {example}); "
                           f"nothing written. Check that evaluator.{name}.model={model} serves a chat model that "
                           "answers the prompt (invalid answers are not cached: a rerun asks again)")
        log.warning(f"{name}: {c['invalid']} of {c['answers']} answers were invalid (neither yes nor no; {example}); "
                    "they are left out of P-non, counted as 'invalid' per row, and not cached")


def run(argv: list[str]) -> Path:
    args = parse_args(argv)
    missing = [f"{k}={c}" for k in REPEATABLE for c in args[k] if not Path(c).exists()]
    if missing:  # before any image is scored
        raise ConfigError(f"{', '.join(missing)}: no such file or folder; give a run folder, its weights.pt or an "
                          "attacker's folder (ulrzoo attack train ...)")
    paths = model_paths(args)
    out, setting = output_folder(args)
    dataset = load_set(args)          # the set's checks, then the evaluators' settings: a config error leaves
    panel = build_panel(args, out)    # nothing behind (not even an empty OUT)
    writable_output(out, setting)     # before any image is scored
    with folder_lock(out, "evaluation"):
        return _evaluate(args, out, paths, panel, dataset)


def _evaluate(args: dict, out: Path, paths: dict[str, Path], panel: evaluators.Panel, dataset) -> Path:
    started = time.perf_counter()
    samples = list(dataset)
    # Rows are built, scored and dropped one at a time (130 views at 384 are 57 MB a row); only one example
    # per category is kept for the report's figure.
    makers = [(None, lambda r=r: evaluate.raw_row(samples, r, args["show"])) for r in args["resolutions"]]
    makers += [(f"{key}={c}", lambda c=c, src=src: evaluate.model_row(c, samples, src, args["device"]))
               for src, key in (("sr", "ckpt"), ("attack", "attack")) for c in args[key]]
    results_rows, verdicts_of, views_of = [], [], []
    examples = evaluate.example_views([], samples)
    for arg, make in makers:
        row = make()
        verdicts = panel.row_verdicts(row.views, samples)
        log.info(f"{row.key}: {len(samples)} images scored by {', '.join(panel.names)}")
        entry = {"key": row.key, "source": row.source, "resolution": row.resolution, "model": row.model,
                 "model_dir": row.model_dir, "p_non": evaluate.table_of(verdicts, samples)}
        if row.output_size is not None:
            entry["output_size"] = row.output_size
        if row.resolution < evaluate.SIZE or row.source != "raw":
            fidelity = evaluate.region_fidelity(row.views, samples)
            if fidelity:
                entry["regions"] = fidelity
        seg = evaluate.segmentation(row, samples) if row.preds else None
        if seg:
            entry["segmentation"] = seg
        results_rows.append(entry | {"arg": arg, "label": row.label})
        verdicts_of.append(verdicts)
        views_of.append({k.split("/", 1)[0]: v for k, v in evaluate.example_views([row], samples, full=False).items()})
        del row
    unique_keys(results_rows, paths)
    per_image = {}
    for entry, verdicts, views in zip(results_rows, verdicts_of, views_of):
        entry.pop("arg")
        if entry["source"] == "raw":
            entry.pop("label")
        per_image[entry["key"]] = [{"name": s.name, **v} for s, v in zip(samples, verdicts)]
        examples.update({f"{cat}/{entry['key']}": view for cat, view in views.items()})
    check_answers(per_image, args)
    paired = evaluate.comparisons(results_rows, verdicts_of)
    full = next((r for r in results_rows if r["source"] == "raw" and r["resolution"] == evaluate.SIZE), None)
    examples_file = out / "privacy_examples.npz"
    buf = io.BytesIO()
    np.savez_compressed(buf, **examples)
    atomic_write_bytes(examples_file, buf.getvalue())
    truth = sum(1 for s in samples if s.has_truth)
    block = {
        "set": {"data": args["data"], "root": args["data_settings"].get("root"), "n": len(samples),
                "categories": {c: sum(1 for s in samples if s.category == c) for c in sorted({s.category for s in samples})},
                "with_ground_truth": truth, "split": args["data_settings"].get("split") if args["data"] == "privacy_synthetic"
                else None},
        "show": args["show"], "show_note": "how a low-resolution view is shown to every evaluator (the paper does "
                                           "not say); SR outputs are resized to 384 when smaller",
        "resolutions": args["resolutions"], "evaluators": list(panel.names),
        "settings": panel.settings(),
        "rules": {**score.RULES, **panel.rules()},
        "reader_rule": "with ground truth, ocr runs only where the truth holds a text secret and face only where "
                       "it holds a face box; without it both run on every image",
        "rows": results_rows,
        "calibration": evaluate.calibration(full["p_non"], panel) if full else None,
        "comparisons": paired,
        "comparison_rule": "McNemar's exact two-sided test on the images both rows were scored on; "
                           f"p < {evaluate.ALPHA}: the row with more discordant leaks leaks more",
        "seconds": {"total": time.perf_counter() - started, **panel.seconds},
        "examples": examples_file.name,
        "images": per_image,
    }
    path = out / "results.json"
    existing = {}
    if path.exists():
        try:
            existing = json.loads(path.read_text())
        except ValueError as err:
            raise ConfigError(f"{path} exists but is not JSON ({err}); move it away, it is not overwritten") from err
    old_rows = {r.get("key") for r in ((existing.get("privacy") or {}).get("rows") or []) if isinstance(r, dict)} \
        if isinstance(existing, dict) and isinstance(existing.get("privacy"), dict) else set()
    lost = sorted(old_rows - {r["key"] for r in results_rows}, key=str)
    if lost:
        log.warning(f"{path}: the earlier privacy block's rows {', '.join(map(str, lost))} are replaced by this "
                    "evaluation's (give out= another folder to keep both)")
    atomic_write_json(path, {**(existing if isinstance(existing, dict) else {}), "privacy": block})
    print(format_table(results_rows))
    for e in results_rows:
        if e.get("regions"):
            print(f"{e['key']:<28} private regions: PSNR {_fmt(e['regions']['psnr'])} dB  SSIM "
                  f"{_fmt(e['regions']['ssim'])} (n={e['regions']['n']})")
    for c in paired:
        print(f"{c['a']} vs {c['b']} [{c['evaluator']}]: {c['a_only']} vs {c['b_only']} discordant of {c['n']}, "
              f"p {c['p']:.3g}: {c['verdict']}")
    if block["calibration"]:
        print("calibration (recall at 384): " + "  ".join(
            f"{k} {v['recall_384']:.3f} (n={v['n']}" + (f", chance {v['chance']:.3f}" if v.get("chance") else "") + ")"
            for k, v in block["calibration"].items() if v["recall_384"] is not None))
    log.info(f"evaluation took {block['seconds']['total']:.1f} s")
    print(f"results: {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    doc = __doc__ + "\n" + settings.help_text(settings.PRIVACY) if any(a in ("-h", "--help", "help") for a in argv) else __doc__
    return run_main(doc, run, argv, (ConfigError, FileNotFoundError, CheckpointFormatError,
                                     CorruptFileError, FolderDataError, LabelValueError),
                    runtime=(VLMError,))   # the endpoint failing is a runtime error (1), a bad setting a config one (2)


if __name__ == "__main__":
    sys.exit(main())
