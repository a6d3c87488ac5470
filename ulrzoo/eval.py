"""Evaluate any model file on any dataset (zero-shot): the same test metrics as a run, into results.json.

    python -m ulrzoo.eval ckpt=PATH [out=DIR] [device=auto|cpu|cuda] [force=true] [config overrides...]
    python -m ulrzoo.eval ckpt=outputs/runs/ours-deeplab/quick-seed0 data=folder data.images=D data.labels=L \\
        data.label_map=nyu40

`ckpt` is a run folder or its weights.pt, or the authors' checkpoint converted with `ulrzoo.convert`.
The overrides choose the data (any `data=` config and its keys); the image size, the degradation and the
depth input are the model's own (a run's stored config; the authors' chain for their checkpoint). Nothing
trains. The model runs through ``ulrzoo.inference.ULRModel``, the network every inference path uses. The
results go to `out` (default `<paths.output_dir>/eval/<model>/<data>`): results.json with an `eval` block
(model file, data, overrides), the model's `run` identity and the test metrics, as a run writes them.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

from ulrzoo import __version__
from ulrzoo.checkpoint import LoadedModel, load_checkpoint
from ulrzoo.cli import KeyValueArgs
from ulrzoo.compose import compose
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.errors import CheckpointFormatError, ConfigError
from ulrzoo.identity import MODEL_ROOTS, override_root
from ulrzoo.inference import resolve_device
from ulrzoo.io import atomic_write_json
from ulrzoo.metrics.efficiency import efficiency
from ulrzoo.pipeline import ULRPipeline
from ulrzoo.plan import Plan

ARGS = KeyValueArgs(
    "python -m ulrzoo.eval",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint"},
    optional={"out": ("", "where results.json goes (default <paths.output_dir>/eval/<model>/<data>)"),
              "device": ("auto", "auto | cpu | cuda[:N]")},
    extra="config overrides choose the dataset: data=sunrgbd data.root=DIR | data=nyuv2 data.root=DIR |\n"
          "  data=folder data.images=DIR data.labels=DIR [data.label_map=nyu40] | data=synthetic",
)


def eval_config(model: LoadedModel, overrides: list[str]) -> DictConfig:
    """The config that describes the data for this model: the user's data overrides on the model's own
    pipeline, backbone, image sizes, degradation and depth input (which the overrides cannot change)."""
    scale = model.run.get("scale", "paper") if model.config is None else model.config["scale"]["name"]
    base = [f"+pipeline={model.pipeline}", f"+seg={model.seg_name}", f"scale={scale}"]
    banned = [o for o in overrides if override_root(o) in MODEL_ROOTS]
    if banned:
        raise ConfigError(f"eval: {banned} would change the model; the degradation and sizes are the model's own "
                          f"(overrides of {', '.join(sorted(MODEL_ROOTS))} are refused)")
    if model.use_depth and not any(o.split("=", 1)[0].lstrip("+") == "data.depth" for o in overrides):
        base.append("data.depth=true")  # an RGB-D model is scored on RGB-D data
    cfg = compose(base + overrides)
    if model.config is not None:  # a run: its exact sizes and degradation
        OmegaConf.set_struct(cfg, False)
        cfg.scale = OmegaConf.create(model.config["scale"])
        cfg.degrade = OmegaConf.create(model.config["degrade"])
    return cfg


def _default_out(cfg: DictConfig, model: LoadedModel) -> Path:
    run = model.run
    name = (f"{run['pipeline']}-{run['seg']}-{run.get('scale')}-seed{run['seed']}" if "seed" in run
            else model.path.stem)
    return Path(cfg.paths.output_dir) / "eval" / name / str(cfg.data.get("name") or "data")


def evaluate(ckpt: str | Path, overrides: list[str], out: str | Path | None = None,
             device: str = "auto") -> dict[str, Any]:
    """Test a model file on the data the overrides choose; writes and returns results.json's content."""
    model = load_checkpoint(ckpt)
    if model.seg is None:
        raise ConfigError(f"eval: {model.path} is an SR-only model ({model.pipeline}); eval scores segmentations")
    cfg = eval_config(model, overrides)
    plan = Plan.from_config(cfg)
    sr = nn.Identity() if model.input == "hr" else model.sr  # PP-384 is scored on the HR image, as in its run
    module = ULRPipeline(sr=sr, seg=model.seg, recipe=plan.recipe.for_inference(), sr_in_size=model.sr_in,
                         num_classes=int(cfg.num_classes), ignore_index=int(cfg.ignore_index),
                         count_background=bool(cfg.count_background), use_depth=model.use_depth)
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
    out_dir = Path(out) if out else _default_out(cfg, model)
    results = {
        "eval": {"ckpt": str(model.path), "format": model.format, "data": cfg.data.get("name"),
                 "overrides": list(overrides), "degradation": repr(instantiate(cfg.degrade)),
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


def _summary(results: dict) -> str:
    t, e = results["test"], results["eval"]
    return (f"ulrzoo eval · {results['run'].get('pipeline')} × {results['run'].get('seg')} on {e['data']} "
            f"({t['images']} images)\n  mIoU {t['mIoU']:.4f}   mAcc {t['mAcc']:.4f}   pixel acc {t['pixel_acc']:.4f}"
            f"   ARI {t['ARI']:.4f}   BF {t['BF']:.4f}\nresults: {Path(results['run']['dir']) / 'results.json'}")


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 1 runtime error, 2 usage or config error)."""
    parsed = ARGS.parse(sys.argv[1:] if argv is None else argv)
    if isinstance(parsed, int):
        return parsed
    own, overrides = parsed
    try:
        results = evaluate(own["ckpt"], overrides, own["out"] or None, own["device"])
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (FileNotFoundError, CheckpointFormatError, ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(_summary(results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
