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
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.core.io import CorruptFileError, atomic_write_bytes, atomic_write_json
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
    try:
        args["resolutions"] = [int(r) for r in settings.as_list(args["resolutions"])]
    except (TypeError, ValueError):
        raise ConfigError(f"resolutions={args['resolutions']}: expected integers, e.g. 384,32,16,8") from None
    args["evaluators"] = [str(n) for n in settings.as_list(args["evaluators"]) if n]
    default_names, _ = settings.defaults(settings.PRIVACY)
    classes = {n: evaluators.find(n, args["evaluator"].get(n)) for n in args["evaluators"]}
    if not classes or any(c is None for c in classes.values()):
        raise ConfigError(f"evaluator={','.join(args['evaluators'])}: choose from "
                          f"{', '.join(evaluators.available(args['evaluator'], default_names['evaluators']))} "
                          "(comma-separated)")
    return args


def load_set(args: dict):
    data = args["data_settings"]
    if args["data"] == "privacy_folder":
        if not data.get("root"):
            raise ConfigError("data=privacy_folder needs data.root=DIR (one subfolder per category)")
        return PrivacyFolder(data["root"], label_map=data["label_map"])
    return PrivacySynthetic(split=data["split"], num=None if data.get("num") is None else int(data["num"]))


def build_panel(args: dict, out: Path) -> evaluators.Panel:
    """The chosen evaluators (``evaluator=``), each built from its ``evaluator.<name>.*`` settings."""
    default_names, _ = settings.defaults(settings.PRIVACY)
    return evaluators.Panel(evaluators.build(args["evaluators"], args["evaluator"], out, default_names["evaluators"]))


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def format_table(rows: list[dict]) -> str:
    """Row x evaluator, P-non for the whole set and per category."""
    lines = []
    for r in rows:
        for name, t in r["p_non"].items():
            cells = "  ".join(f"{c} {_fmt(v['p_non'])} (n={v['n']})" for c, v in t.items()
                              if isinstance(v, dict) and v["n"])
            lines.append(f"{r['key']:<28} {name:<18} {cells}")
    return "\n".join(lines)


def run(argv: list[str]) -> Path:
    args = parse_args(argv)
    missing = [f"{k}={c}" for k in REPEATABLE for c in args[k] if not Path(c).exists()]
    if missing:  # before any image is scored
        raise ConfigError(f"{', '.join(missing)}: no such file or folder; give a run folder, its weights.pt or an "
                          "attacker's folder (ulrzoo attack train ...)")
    started = time.perf_counter()
    samples = list(load_set(args))
    out = Path(args["out"] or Path("outputs") / "privacy" / args["data"])
    out.mkdir(parents=True, exist_ok=True)
    panel = build_panel(args, out)
    # Rows are built, scored and dropped one at a time (130 views at 384 are 57 MB a row); only one example
    # per category is kept for the report's figure.
    makers = [(lambda r=r: evaluate.raw_row(samples, r, args["show"])) for r in args["resolutions"]]
    makers += [(lambda c=c, src=src: evaluate.model_row(c, samples, src, args["device"]))
               for src, key in (("sr", "ckpt"), ("attack", "attack")) for c in args[key]]
    results_rows, per_image = [], {}
    examples = evaluate.example_views([], samples)
    for make in makers:
        row = make()
        verdicts = panel.row_verdicts(row.views, samples)
        log.info(f"{row.key}: {len(samples)} images scored by {', '.join(panel.names)}")
        entry = {"key": row.key, "source": row.source, "resolution": row.resolution, "model": row.model,
                 "model_dir": row.model_dir, "p_non": evaluate.table_of(verdicts, samples)}
        seg = evaluate.segmentation(row, samples) if row.preds else None
        if seg:
            entry["segmentation"] = seg
        results_rows.append(entry)
        per_image[row.key] = [{"name": s.name, **v} for s, v in zip(samples, verdicts)]
        examples.update(evaluate.example_views([row], samples, full=False))
        del row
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
    atomic_write_json(path, {**existing, "privacy": block})
    print(format_table(results_rows))
    if block["calibration"]:
        print("calibration (recall at 384): " + "  ".join(f"{k} {v['recall_384']:.3f} (n={v['n']})"
                                                         for k, v in block["calibration"].items()
                                                         if v["recall_384"] is not None))
    log.info(f"evaluation took {block['seconds']['total']:.1f} s")
    print(f"results: {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    doc = __doc__ + "\n" + settings.help_text(settings.PRIVACY) if any(a in ("-h", "--help", "help") for a in argv) else __doc__
    return run_main(doc, run, argv, (ConfigError, VLMError, FileNotFoundError, CheckpointFormatError,
                                         CorruptFileError, FolderDataError, LabelValueError))


if __name__ == "__main__":
    sys.exit(main())
