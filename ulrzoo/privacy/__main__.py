"""``python -m ulrzoo.privacy data=privacy_synthetic evaluator=ocr,face [ckpt=RUN ...] [attack=RUN ...] [out=DIR]``

Scores a privacy set raw at 384/32/16/8 and, for each ``ckpt=`` (repeatable), that model's SR output from
its own resolution (``attack=`` the same for attack models: the "P-non under attack" rows), with the chosen
evaluators; prints the P-non table and writes a ``privacy`` block into ``OUT/results.json`` (other blocks
of an existing file are kept). The last line is ``results: <path>``.

Keys:
  data=privacy_synthetic | privacy_folder     data.root=DIR (privacy_folder)   data.label_map=paper14|...
  data.num=N  data.split=test|train            (privacy_synthetic; default 130 test images)
  evaluator=ocr,face,vlm                       (any subset; default ocr,face)
  evaluator.ocr.text_score=0.5  evaluator.ocr.det_side=384  evaluator.face.min_neighbors=5
  evaluator.vlm.base_url=URL  evaluator.vlm.model=NAME  evaluator.vlm.api_key_env=OPENAI_API_KEY
  evaluator.vlm.max_in_flight=4  evaluator.vlm.timeout=60  evaluator.vlm.max_retries=5
  evaluator.vlm.prompts=original,readability   evaluator.vlm.cache_dir=DIR (default OUT/vlm_cache)
  resolutions=384,32,16,8   show=bicubic|nearest|as_is (how a low-resolution view is shown; default bicubic)
  ckpt=RUN_OR_FILE (repeatable)  attack=RUN_OR_FILE (repeatable)  device=cpu|cuda|auto  out=DIR
"""

from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path

import numpy as np

from ulrzoo.cli import run_main
from ulrzoo.data.folder import FolderDataError
from ulrzoo.data.labels import LabelValueError
from ulrzoo.errors import CheckpointFormatError, ConfigError
from ulrzoo.io import CorruptFileError, atomic_write_bytes, atomic_write_json
from ulrzoo.privacy import evaluate, score
from ulrzoo.privacy.face import FaceDetector
from ulrzoo.privacy.folder import PrivacyFolder
from ulrzoo.privacy.ocr import OCRReader
from ulrzoo.privacy.synthetic import PrivacySynthetic
from ulrzoo.privacy.vlm import PROMPTS, VLMClient, VLMError, VLMSettings

DATASETS = ("privacy_synthetic", "privacy_folder")
EVALUATORS = ("ocr", "face", "vlm")
REPEATABLE = ("ckpt", "attack")
DEFAULTS = {"data": "privacy_synthetic", "data.root": None, "data.label_map": "paper14", "data.num": None,
            "data.split": "test", "evaluator": "ocr,face", "evaluator.ocr.text_score": "0.5",
            "evaluator.ocr.det_side": "384", "evaluator.face.min_neighbors": "5",
            "evaluator.vlm.prompts": ",".join(PROMPTS), "evaluator.vlm.cache_dir": None,
            "resolutions": ",".join(map(str, evaluate.RESOLUTIONS)), "show": "bicubic", "device": "cpu",
            "out": None}
VLM_KEYS = {f"evaluator.vlm.{k}" for k in ("base_url", "model", "api_key_env", "timeout", "max_retries",
                                           "backoff", "max_in_flight", "max_tokens")}


def parse_args(argv: list[str]) -> dict:
    """key=value arguments -> settings (``ckpt``/``attack`` collect lists); unknown keys are an error."""
    args: dict = dict(DEFAULTS) | {k: [] for k in REPEATABLE}
    for token in argv:
        key, eq, value = token.partition("=")
        if not eq:
            raise ConfigError(f"argument {token!r}: expected key=value (see python -m ulrzoo.privacy --help)")
        if key in REPEATABLE:
            args[key].append(value)
        elif key in DEFAULTS or key in VLM_KEYS:
            args[key] = value
        else:
            raise ConfigError(f"unknown key {key!r}; keys: {', '.join([*DEFAULTS, *REPEATABLE, *sorted(VLM_KEYS)])}")
    if args["data"] not in DATASETS:
        raise ConfigError(f"data={args['data']}: expected one of {', '.join(DATASETS)}")
    names = [n for n in args["evaluator"].split(",") if n]
    bad = [n for n in names if n not in EVALUATORS]
    if bad or not names:
        raise ConfigError(f"evaluator={args['evaluator']}: choose from {', '.join(EVALUATORS)} (comma-separated)")
    args["evaluator"] = names
    if args["show"] not in evaluate.SHOW_MODES:
        raise ConfigError(f"show={args['show']}: expected one of {', '.join(evaluate.SHOW_MODES)}")
    try:
        args["resolutions"] = [int(r) for r in str(args["resolutions"]).split(",") if r]
    except ValueError:
        raise ConfigError(f"resolutions={args['resolutions']}: expected integers, e.g. 384,32,16,8") from None
    prompts = [p for p in args["evaluator.vlm.prompts"].split(",") if p]
    if any(p not in PROMPTS for p in prompts):
        raise ConfigError(f"evaluator.vlm.prompts: choose from {', '.join(PROMPTS)}")
    args["evaluator.vlm.prompts"] = prompts
    return args


def load_set(args: dict):
    if args["data"] == "privacy_folder":
        if not args["data.root"]:
            raise ConfigError("data=privacy_folder needs data.root=DIR (one subfolder per category)")
        return PrivacyFolder(args["data.root"], label_map=args["data.label_map"])
    return PrivacySynthetic(split=args["data.split"], num=None if args["data.num"] is None else int(args["data.num"]))


def vlm_settings(args: dict) -> VLMSettings:
    s = VLMSettings()
    for key in VLM_KEYS:
        if key in args:
            name = key.rsplit(".", 1)[1]
            setattr(s, name, type(getattr(s, name))(args[key]))
    return s


def build_evaluator(args: dict, out: Path) -> evaluate.Evaluator:
    names = args["evaluator"]
    ocr = face = vlm = None
    if "ocr" in names:
        ocr = OCRReader(text_score=float(args["evaluator.ocr.text_score"]), det_side=int(args["evaluator.ocr.det_side"]))
    if "face" in names:
        face = FaceDetector(min_neighbors=int(args["evaluator.face.min_neighbors"]))
    if "vlm" in names:
        vlm = VLMClient(vlm_settings(args), args["evaluator.vlm.cache_dir"] or out / "vlm_cache")
    return evaluate.Evaluator(names, ocr=ocr, face=face, vlm=vlm, prompts=args["evaluator.vlm.prompts"])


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
                          "attacker's folder (python -m ulrzoo.privacy.attack train ...)")
    started = time.perf_counter()
    samples = list(load_set(args))
    out = Path(args["out"] or Path("outputs") / "privacy" / args["data"])
    out.mkdir(parents=True, exist_ok=True)
    ev = build_evaluator(args, out)
    # Rows are built, scored and dropped one at a time (130 views at 384 are 57 MB a row); only one example
    # per category is kept for the report's figure.
    makers = [(lambda r=r: evaluate.raw_row(samples, r, args["show"])) for r in args["resolutions"]]
    makers += [(lambda c=c, src=src: evaluate.model_row(c, samples, src, args["device"]))
               for src, key in (("sr", "ckpt"), ("attack", "attack")) for c in args[key]]
    results_rows, per_image = [], {}
    examples = evaluate.example_views([], samples)
    for make in makers:
        row = make()
        verdicts = ev.row_verdicts(row, samples)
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
        "set": {"data": args["data"], "root": args["data.root"], "n": len(samples),
                "categories": {c: sum(1 for s in samples if s.category == c) for c in sorted({s.category for s in samples})},
                "with_ground_truth": truth, "split": args["data.split"] if args["data"] == "privacy_synthetic" else None},
        "show": args["show"], "show_note": "how a low-resolution view is shown to every evaluator (the paper does "
                                           "not say); SR outputs are resized to 384 when smaller",
        "resolutions": args["resolutions"], "evaluators": ev.names,
        "settings": {k: v.settings() for k, v in (("ocr", ev.ocr), ("face", ev.face)) if v is not None}
                    | ({"vlm": ev.vlm.s.public()} if ev.vlm else {}),
        "rules": {k: v for k, v in score.RULES.items()},
        "reader_rule": "with ground truth, ocr runs only where the truth holds a text secret and face only where "
                       "it holds a face box; without it both run on every image",
        "rows": results_rows,
        "calibration": evaluate.calibration(full["p_non"]) if full else None,
        "seconds": {"total": time.perf_counter() - started, **ev.seconds},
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
    print(f"evaluation took {block['seconds']['total']:.1f} s")
    print(f"results: {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    return run_main(__doc__, run, argv, (ConfigError, VLMError, FileNotFoundError, CheckpointFormatError,
                                         CorruptFileError, FolderDataError, LabelValueError))


if __name__ == "__main__":
    sys.exit(main())
