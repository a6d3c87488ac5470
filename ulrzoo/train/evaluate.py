"""Zero-shot evaluation of a model file (``evaluate``): the test metrics of a run, on the data the overrides
choose (``ulrzoo.config.eval_data``: the model's own sizes, degradation and depth input), written to results.json
with an ``eval`` block naming the model file and data by their hashes; a results.json of another model or other
data in ``out`` is refused unless forced. The command is ``ulrzoo eval`` (``ulrzoo/cli/eval.py``)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch import nn

from ulrzoo import __version__
from ulrzoo.config.eval_data import data_key, eval_config
from ulrzoo.config.plan import Plan
from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write_json, sha256_file
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.inference.checkpoint import LoadedModel, load_checkpoint
from ulrzoo.inference.model import resolve_device
from ulrzoo.metrics.efficiency import efficiency
from ulrzoo.train.module import ULRPipeline


def _default_out(cfg: DictConfig, model: LoadedModel, model_sha: str, data_sha: str) -> Path:
    """<output_dir>/eval/<readable model>-<model hash>/<data name>-<data hash>: one folder per (model, data)."""
    run = model.run
    name = (f"{run['pipeline']}-{run['seg']}-{run.get('scale')}-seed{run['seed']}" if "seed" in run
            else model.path.stem)
    data = str(cfg.data.get("name") or "data")
    return Path(cfg.paths.output_dir) / "eval" / f"{name}-{model_sha[:8]}" / f"{data}-{data_sha[:8]}"


def _refuse_foreign(results_file: Path, model_sha: str, data_sha: str) -> None:
    """Keep a results.json that another model or other data wrote (or that a run wrote) unless forced."""
    if not results_file.is_file():
        return
    try:
        old = json.loads(results_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        old = None
    block = old.get("eval") if isinstance(old, dict) else None
    if not isinstance(block, dict):
        raise ConfigError(f"eval: {results_file} exists and is not an eval's results (a run's, or unreadable); "
                          "choose another out= (or pass force=true to overwrite it)")
    if (block.get("model_sha256"), block.get("data_key")) != (model_sha, data_sha):
        what = [w for w, same in (("another model file", block.get("model_sha256") == model_sha),
                                  ("other data", block.get("data_key") == data_sha)) if not same]
        raise ConfigError(f"eval: {results_file} holds the results of {' and '.join(what)} (model "
                          f"{block.get('ckpt')}, data {block.get('data')} {block.get('overrides')}); choose "
                          "another out= or leave it out (the default folder is one per model and data), "
                          "or pass force=true to overwrite it")


def evaluate(ckpt: str | Path, overrides: list[str], out: str | Path | None = None,
             device: str = "auto", force: bool = False, degrade_test: str | None = None) -> dict[str, Any]:
    """Test a model file on the data the overrides choose; writes and returns results.json's content.

    force: overwrite a results.json in ``out`` that another model or other data wrote (refused otherwise).
    """
    model = load_checkpoint(ckpt)
    if model.seg is None:
        raise ConfigError(f"eval: {model.path} is an SR-only model ({model.pipeline}); eval scores segmentations")
    cfg = eval_config(model, overrides, degrade_test)
    plan = Plan.from_config(cfg)
    model_sha, data_sha = sha256_file(model.path), data_key(cfg)
    out_dir = Path(out) if out else _default_out(cfg, model, model_sha, data_sha)
    if not force:  # checked before the test pass: a refusal costs nothing
        _refuse_foreign(out_dir / "results.json", model_sha, data_sha)
    sr = nn.Identity() if model.input == "hr" else model.sr  # PP-384 is scored on the HR image, as in its run
    module = ULRPipeline(sr=sr, seg=model.seg, recipe=plan.recipe.for_inference(), sr_in_size=model.sr_in,
                         num_classes=int(cfg.num_classes), ignore_index=int(cfg.ignore_index),
                         count_background=bool(cfg.count_background), use_depth=model.use_depth,
                         out_size=model.model.out_size)
    datamodule = instantiate(cfg.data)
    dev = resolve_device(device)
    trainer = L.Trainer(accelerator="gpu" if dev.type == "cuda" else "cpu", devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    start = time.perf_counter()
    trainer.test(module, datamodule=datamodule, verbose=False)
    test = {**module.test_results, "class_names": list(CLASS_NAMES), "scored_image": plan.scored_image}
    batch = next(iter(datamodule.test_dataloader()))
    depth = module._depth(batch)
    cost = efficiency(module.model, module._input(batch)[:1], None if depth is None else depth[:1], dev)
    results = {
        "eval": {"ckpt": str(model.path), "model_sha256": model_sha, "format": model.format,
                 "data": cfg.data.get("name"), "data_key": data_sha, "overrides": list(overrides),
                 "degradation": repr(instantiate(cfg.data.degradation)),
                 "model_degradation": repr(instantiate(cfg.degrade)), "degrade_test": degrade_test or None,
                 "hr_size": int(cfg.scale.hr), "depth": model.use_depth, "dataset": datamodule.describe(),
                 "ulrzoo_version": __version__},
        "run": {**model.run, "dir": str(out_dir)},
        "test": test,
        "params": cost.pop("params"),
        "efficiency": cost,
        "wall_seconds": {"test": round(time.perf_counter() - start, 2)},
    }
    atomic_write_json(out_dir / "results.json", results)
    return results


