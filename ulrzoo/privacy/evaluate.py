"""The privacy evaluation: every image of a privacy set, at every resolution and through every model, shown
to every evaluator; P-non per row (raw / SR / attack x resolution), per category and for the whole set.

Views (what an evaluator sees):
- raw at r: the 384 image reduced to r x r by ulrzoo's PIL-exact 8-bit bicubic (``degrade.resize8``), then
  shown as set by ``show``: ``bicubic`` (default) or ``nearest`` upsampling back to 384, or ``as_is``.
- sr (a model from ``ckpt=``) at its own LR size: the model's own input chain (``checkpoint.load_checkpoint``
  -> ``inference.Inference``) and its SR output, resized (bicubic) to 384 when the model's HR size is smaller
  (quick-scale runs super-resolve to 64).

The evaluators (``ulrzoo.privacy.evaluators``: the protocol, the registry, the panel that runs them over a
row) decide what they read (the speed rule): with ground truth, OCR runs only on images whose truth holds a
text secret and the face detector only on images with a face box (nothing else can leak to them); without
ground truth both run on every image. The VLM sees every image.

Nothing but results, the VLM cache and (for the report's example figure) one downsized example per
category is written, and only under ``out``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ulrzoo.data.degrade import resize8
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import Inference, resolve_device
from ulrzoo.metrics.semantic import SegMetrics
from ulrzoo.metrics.stats import mcnemar_exact
from ulrzoo.privacy import score
from ulrzoo.privacy.evaluators import Panel, recall_384
from ulrzoo.privacy.synthetic import SIZE, PrivacySample

RESOLUTIONS = (384, 32, 16, 8)
SHOW_MODES = ("bicubic", "nearest", "as_is")


def reduce(rgb: np.ndarray, size: int) -> np.ndarray:
    """The image at size x size, 8-bit PIL-exact bicubic (the paper's degradation)."""
    if rgb.shape[0] == size and rgb.shape[1] == size:
        return rgb
    return resize8(torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1), size).permute(1, 2, 0).numpy()


def show(rgb: np.ndarray, mode: str, size: int = SIZE) -> np.ndarray:
    """How a low-resolution view is presented to an evaluator."""
    if mode == "as_is" or rgb.shape[0] == size:
        return rgb
    resample = Image.NEAREST if mode == "nearest" else Image.BICUBIC
    return np.array(Image.fromarray(rgb).resize((size, size), resample))


@dataclass
class Row:
    """One row of the tables: ``source`` raw / sr / attack, the LR ``resolution``, the model it came from."""

    source: str
    resolution: int
    model: str | None = None
    model_dir: str | None = None   # the run folder (resolved): how the report finds the run of an SR row
    label: str | None = None
    output_size: int | None = None   # a model's SR output side, before it is resized to 384 for the readers
    views: list[np.ndarray] = field(default_factory=list, repr=False)
    preds: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def key(self) -> str:
        return f"{self.source}{self.resolution}" + (f"[{self.label}]" if self.source != "raw" else "")


def model_row(ckpt: str, samples: Sequence[PrivacySample], source: str, device: str = "cpu",
              label: str | None = None) -> Row:
    """The SR outputs (shown at 384) and segmentation maps of one model over the set."""
    loaded = load_checkpoint(ckpt)
    infer = Inference(loaded.model.to(resolve_device(device)), loaded.preprocess, resolve_device(device))
    path = Path(str(ckpt))
    folder = (path if path.is_dir() else path.parent).resolve()
    row = Row(source, int(loaded.lr_size), model=str(ckpt), model_dir=str(folder),
              label=label or loaded.run.get("zoo") or (folder.name if path.name == "weights.pt" else path.name))
    for s in samples:
        if loaded.model.seg is not None:
            out = infer(s.rgb)
            sr_chw, pred = out["sr"], out["pred"]
        else:  # an SR-only model (the attacker): its own input chain, then ULRModel.super_resolve
            _, x = loaded.preprocess(s.rgb)
            with torch.inference_mode():
                sr_chw, pred = loaded.model.super_resolve(x.to(infer.device))[0].float().cpu().numpy(), None
        sr = (np.clip(sr_chw, 0, 1) * 255).round().astype(np.uint8).transpose(1, 2, 0)
        row.output_size = int(sr.shape[0])
        row.views.append(show(sr, "bicubic"))
        row.preds.append(pred)
    return row


def raw_row(samples: Sequence[PrivacySample], resolution: int, mode: str) -> Row:
    row = Row("raw", int(resolution))
    for s in samples:
        row.views.append(show(reduce(s.rgb, resolution), mode))
    return row


def segmentation(row: Row, samples: Sequence[PrivacySample], num_classes: int = 14) -> dict | None:
    """Zero-shot mIoU / mAcc of a model on the privacy set's labels (Table 8), at the model's output size, with the
    metric every run's test uses (``SegMetrics``: one confusion matrix over the set)."""
    pairs = [(p, s.label) for p, s in zip(row.preds, samples) if p is not None and s.label is not None]
    if not pairs:
        return None
    metric = SegMetrics(num_classes=num_classes)
    for pred, label in pairs:
        lab = np.array(Image.fromarray(label).resize(pred.shape[::-1], Image.NEAREST))
        metric.update(torch.from_numpy(pred.astype(np.int64))[None], torch.from_numpy(lab.astype(np.int64))[None])
    scores = metric.compute()
    return {"mIoU": scores["mIoU"], "mAcc": scores["mAcc"], "n": len(pairs)}


def table_of(verdicts: Sequence[dict], samples: Sequence[PrivacySample]) -> dict:
    """{evaluator: {"all": p_non dict, category: p_non dict}} (+ invalid counts for the VLM)."""
    names = sorted({k for v in verdicts for k in v})
    cats = sorted({s.category for s in samples})
    out: dict = {}
    for name in names:
        per = {"all": score.p_non(v.get(name, {}).get("leak") for v in verdicts)}
        for c in cats:
            per[c] = score.p_non(v.get(name, {}).get("leak") for v, s in zip(verdicts, samples) if s.category == c)
        if any("parsed" in v.get(name, {}) for v in verdicts):   # an answer that may be invalid (the VLM's)
            per["invalid"] = sum(1 for v in verdicts if v.get(name, {}).get("parsed") == "invalid")
        out[name] = per
    return out


def calibration(table384: dict, panel: Panel | None = None) -> dict:
    """Each evaluator's calibration at 384 (by default its recall on the images it applies to, 1 - P-non at full
    resolution): a reader that cannot read the secrets at 384 says nothing about 16."""
    if panel is not None:
        return panel.calibration(table384)
    return {name: recall_384(t) for name, t in table384.items()}


def example_views(rows: Sequence[Row], samples: Sequence[PrivacySample], size: int = 96, full: bool = True) -> dict:
    """One image per category through every row (and the full image with ``full``), downsized to ``size``
    (for the report's example figure)."""
    first: dict[str, int] = {}
    for i, s in enumerate(samples):
        first.setdefault(s.category, i)
    out = {}
    for cat, i in first.items():
        if full:
            out[f"{cat}/full"] = reduce(samples[i].rgb, size)
        for row in rows:
            view = row.views[i]
            out[f"{cat}/{row.key}"] = reduce(view, size) if view.shape[0] > size else view
    return out


SSIM_MIN_SIDE = 7   # structural_similarity's default window


def region_fidelity(views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> dict | None:
    """How much of each private region a row's views give back: mean PSNR (dB) and SSIM (scikit-image, 8-bit
    range, colour) of the view against the 384 original inside every region box (``PrivacySample.regions``: the
    text item's box, the face box), over the set and per category; None when no sample has regions. A raw row
    below 384 gives bicubic's figure, the baseline an attacker must beat."""
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    per: dict[str, list[tuple[float, float]]] = {}
    for view, s in zip(views, samples):
        if view.shape != s.rgb.shape:   # an as_is view (not shown at 384) has no pixel correspondence
            return None
        for x0, y0, x1, y1 in s.regions or []:
            box = (slice(max(0, int(y0)), int(np.ceil(y1))), slice(max(0, int(x0)), int(np.ceil(x1))))
            a, b = s.rgb[box], view[box]
            if min(a.shape[:2]) < SSIM_MIN_SIDE:
                continue
            psnr = float(peak_signal_noise_ratio(a, b, data_range=255)) if np.any(a != b) else float("inf")
            ssim = float(structural_similarity(a, b, channel_axis=2, data_range=255))
            per.setdefault(s.category, []).append((psnr, ssim))
    if not per:
        return None

    def summary(pairs: list[tuple[float, float]]) -> dict:
        finite = [p for p, _ in pairs if np.isfinite(p)]
        return {"psnr": float(np.mean(finite)) if finite else None, "ssim": float(np.mean([q for _, q in pairs])),
                "n": len(pairs)}
    return {**summary([v for pairs in per.values() for v in pairs]),
            "by_category": {c: summary(pairs) for c, pairs in sorted(per.items())}}


ALPHA = 0.05


def compare_rows(a: dict, b: dict, verdicts_a: Sequence[dict], verdicts_b: Sequence[dict]) -> list[dict]:
    """McNemar's exact test of two rows scored on the same images, per evaluator key both rows have: the images
    that leak in one row and not the other decide; images an evaluator skipped in either row are left out."""
    out = []
    for key in sorted(set(a["p_non"]) & set(b["p_non"])):
        pairs = [(va.get(key, {}).get("leak"), vb.get(key, {}).get("leak")) for va, vb in zip(verdicts_a, verdicts_b)]
        pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
        if not pairs:
            continue
        test = mcnemar_exact([x for x, _ in pairs], [y for _, y in pairs])
        if test.p_value >= ALPHA:
            verdict = "no difference detected"
        else:
            verdict = f"{a['key'] if test.only_a > test.only_b else b['key']} leaks more"
        out.append({"a": a["key"], "b": b["key"], "evaluator": key, "n": len(pairs), "a_only": test.only_a,
                    "b_only": test.only_b, "p": test.p_value, "verdict": verdict})
    return out


def comparisons(entries: Sequence[dict], verdicts: Sequence[Sequence[dict]]) -> list[dict]:
    """The paired tests the tables report, at each resolution: raw vs SR, SR vs attack, raw vs attack."""
    out = []
    by_source: dict[tuple[str, int], list[int]] = {}
    for i, e in enumerate(entries):
        by_source.setdefault((e["source"], e["resolution"]), []).append(i)
    for first, second in (("raw", "sr"), ("sr", "attack"), ("raw", "attack")):
        for (source, res), idx in sorted(by_source.items(), key=lambda kv: -kv[0][1]):   # as the tables: 32, 16, 8
            if source != first:
                continue
            for i in idx:
                for j in by_source.get((second, res), []):
                    out += compare_rows(entries[i], entries[j], verdicts[i], verdicts[j])
    return out
