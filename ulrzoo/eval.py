"""Evaluate any model file on any dataset (zero-shot): the same test metrics as a run, into results.json.

    python -m ulrzoo.eval ckpt=PATH [out=DIR] [device=auto|cpu|cuda] [config overrides...]
    python -m ulrzoo.eval ckpt=outputs/runs/ours-deeplab/quick-seed0 data=folder data.images=D data.labels=L \\
        data.label_map=nyu40

`ckpt` is a run folder or its weights.pt, or the authors' checkpoint converted with `ulrzoo.convert`.
The overrides choose the data (any `data=` config and its keys); the image size and the degradation are
the model's own (a run's stored config; the authors' chain for their checkpoint, simulated by ulrzoo's
PIL-matched bicubic within 1/255, where `predict` uses PIL itself). Nothing trains. The results go to
`out` (default `<paths.output_dir>/eval/<model>/<data>`): results.json with an `eval` block (model file,
data, overrides), the model's `run` identity and the test metrics, as a run writes them.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ulrzoo import __version__
from ulrzoo.checkpoint import CheckpointFormatError, LoadedModel, load_checkpoint
from ulrzoo.config import ConfigError, compose
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.io import atomic_write_json
from ulrzoo.pipeline import Recipe, ULRPipeline

USAGE = """usage: python -m ulrzoo.eval ckpt=PATH [out=DIR] [device=auto|cpu|cuda] [overrides...]
  ckpt       a run folder or its weights.pt, or a converted authors' checkpoint
  out        where results.json goes (default <paths.output_dir>/eval/<model>/<data>)
  overrides  the dataset: data=sunrgbd data.root=DIR | data=nyuv2 data.root=DIR |
             data=folder data.images=DIR data.labels=DIR [data.label_map=nyu40] | data=synthetic"""
_OWN_KEYS = ("ckpt", "out", "device")


def parse_args(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """Split `key=value` arguments into eval's own settings and config overrides."""
    own: dict[str, str] = {"device": "auto"}
    overrides: list[str] = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise ConfigError(f"argument {arg!r} is not key=value\n{USAGE}")
        if key in _OWN_KEYS:
            own[key] = value
        else:
            overrides.append(arg)
    if not own.get("ckpt"):
        raise ConfigError(f"missing ckpt=PATH\n{USAGE}")
    return own, overrides


def eval_config(model: LoadedModel, overrides: list[str]) -> DictConfig:
    """The config that describes the data for this model: the user's data overrides on the model's own
    pipeline, backbone, image sizes and degradation (which the overrides cannot change)."""
    base = [f"+pipeline={model.pipeline}", f"+seg={model.seg_name}",
            f"scale={model.run.get('scale', 'paper') if model.config is None else model.config['scale']['name']}"]
    banned = [o for o in overrides if o.split("=")[0].lstrip("+~").split(".")[0] in ("degrade", "scale", "pipeline", "seg")]
    if banned:
        raise ConfigError(f"eval: {banned} would change the model; the degradation and sizes are the model's own")
    cfg = compose(base + overrides)
    if model.config is not None:  # a run: its exact sizes and degradation
        OmegaConf.set_struct(cfg, False)
        cfg.scale = OmegaConf.create(model.config["scale"])
        cfg.degrade = OmegaConf.create(model.config["degrade"])
    return cfg


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("eval: device=cuda requested but no CUDA device is available; use device=cpu")
    return torch.device(name)


def _default_out(cfg: DictConfig, model: LoadedModel) -> Path:
    run = model.run
    name = (f"{run['pipeline']}-{run['seg']}-{run.get('scale')}-seed{run['seed']}" if "seed" in run
            else model.path.stem)
    return Path(cfg.paths.output_dir) / "eval" / name / str(cfg.data.get("name") or "data")


def evaluate(ckpt: str | Path, overrides: list[str], out: str | Path | None = None,
             device: str = "auto") -> dict[str, Any]:
    """Test a model file on the data the overrides choose; writes and returns results.json's content."""
    from ulrzoo.run import SCORED_IMAGE, efficiency  # run.py's own definitions of both

    model = load_checkpoint(ckpt)
    if model.seg is None:
        raise ConfigError(f"eval: {model.path} is an SR-only model ({model.pipeline}); eval scores segmentations")
    cfg = eval_config(model, overrides)
    recipe = dataclasses.replace(Recipe.from_config(cfg.pipeline), train=(), weights={})
    module = ULRPipeline(sr=model.sr, seg=model.seg, recipe=recipe, sr_in_size=model.sr_in,
                         num_classes=int(cfg.num_classes), ignore_index=int(cfg.ignore_index),
                         count_background=bool(cfg.count_background), grid_rows=int(cfg.grid_rows))
    datamodule = instantiate(cfg.data)
    dev = _device(device)
    trainer = L.Trainer(accelerator="gpu" if dev.type == "cuda" else "cpu", devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    start = time.perf_counter()
    trainer.test(module, datamodule=datamodule, verbose=False)
    sr_from = cfg.pipeline.sr_from
    test = {**module.test_results, "class_names": list(CLASS_NAMES), "scored_image": SCORED_IMAGE[sr_from]}
    cost = efficiency(module, datamodule, dev)
    out_dir = Path(out) if out else _default_out(cfg, model)
    results = {
        "eval": {"ckpt": str(model.path), "format": model.format, "data": cfg.data.get("name"),
                 "overrides": list(overrides), "degradation": repr(instantiate(cfg.degrade)),
                 "hr_size": int(cfg.scale.hr), "dataset": datamodule.describe(), "ulrzoo_version": __version__},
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
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        print(USAGE)
        return 0
    try:
        own, overrides = parse_args(argv)
        results = evaluate(own["ckpt"], overrides, own.get("out"), own["device"])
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
