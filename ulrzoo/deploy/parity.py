"""How far a backend is from the eager fp32 model: logits, labels and mIoU on a model's own data split.

Frames come from the data the model is scored on (``ulrzoo.train.evaluate.eval_config``: a run's own data, sizes and
degradation; the synthetic set at the model's scale for the authors' checkpoint), each reduced by the model's
own preprocessing, so every backend sees exactly the frames ``predict`` would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from ulrzoo.config.eval_data import eval_config
from ulrzoo.deploy.formats import Runner
from ulrzoo.inference.checkpoint import LoadedModel
from ulrzoo.metrics.semantic import SegMetrics

LOGIT_TOLERANCE = 1e-4      # fp32 exports: max |logit difference| to eager
LABEL_AGREEMENT = 0.9999    # fp32 exports: fraction of equal labels


@dataclass
class Split:
    """A data split as the deployed model takes it: uint8 frames (N, h, w, 3) and ground-truth labels (N, H, W)."""

    frames: np.ndarray
    labels: np.ndarray
    name: str


def load_split(loaded: LoadedModel, split: str = "test", limit: int | None = None,
               data_overrides: tuple[str, ...] = ()) -> Split:
    """The model's ``split`` (its first ``limit`` images), through the model's own preprocessing."""
    cfg = eval_config(loaded, list(data_overrides))
    if loaded.config is not None and not data_overrides:   # a run: its own data (splits, folders), not the default
        OmegaConf.set_struct(cfg, False)
        cfg.data = OmegaConf.create(loaded.config["data"])
    datamodule = instantiate(cfg.data)
    dataset = datamodule.whole_split_dataloader(split).dataset
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    frames, labels = [], []
    for i in range(n):
        sample = dataset[i]
        hr = (sample["hr"].clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
        frames.append(loaded.preprocess(hr)[0])
        labels.append(sample["label"].numpy())
    return Split(np.stack(frames), np.stack(labels), f"{cfg.data.get('name')}/{split}")


def run_batches(runner: Runner, frames: np.ndarray, batch: int = 8) -> dict[str, np.ndarray]:
    parts = [runner(frames[i:i + batch]) for i in range(0, len(frames), batch)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def miou(labels: np.ndarray, truth: np.ndarray, num_classes: int = 14, ignore_index: int = 255) -> float:
    metric = SegMetrics(num_classes=num_classes, ignore_index=ignore_index)
    metric.update(torch.from_numpy(labels.astype(np.int64)), torch.from_numpy(truth.astype(np.int64)))
    return float(metric.compute()["mIoU"])


def compare(reference: dict[str, np.ndarray], candidate: dict[str, np.ndarray],
            truth: np.ndarray | None = None) -> dict[str, float | None]:
    """Agreement of ``candidate``'s outputs with ``reference``'s (and the mIoU of both, given the truth)."""
    out: dict[str, float | None] = {
        "images": int(len(reference["labels"])),
        "label_agreement": float(np.mean(reference["labels"] == candidate["labels"])),
        "max_logit_diff": (float(np.max(np.abs(reference["logits"] - candidate["logits"])))
                           if "logits" in reference and "logits" in candidate else None)}
    if truth is not None:
        out["mIoU_reference"] = miou(reference["labels"], truth)
        out["mIoU"] = miou(candidate["labels"], truth)
        out["mIoU_change_points"] = 100 * (out["mIoU"] - out["mIoU_reference"])
    return out


def fp32_parity_holds(result: dict) -> bool:
    """The export bar: labels equal on >= 99.99% of the pixels, logits within 1e-4 (when both were compared)."""
    logits_ok = result["max_logit_diff"] is None or result["max_logit_diff"] <= LOGIT_TOLERANCE
    return result["label_agreement"] >= LABEL_AGREEMENT and logits_ok
