"""Evaluate any model file on any dataset (zero-shot): the same test metrics as a run, into results.json.

    python -m ulrzoo.eval ckpt=PATH [out=DIR] [device=auto|cpu|cuda] [force=true] [degrade_test=NAME]
                          [config overrides...]
    python -m ulrzoo.eval ckpt=outputs/runs/ours-deeplab/quick-seed0 data=folder data.images=D data.labels=L \\
        data.label_map=nyu40

`ckpt` is a run folder or its weights.pt, or the authors' checkpoint converted with `ulrzoo.convert`.
The overrides choose the data (any `data=` config and its keys); the image size, the degradation and the
depth input are the model's own (a run's stored config; the authors' chain for their checkpoint). Nothing
trains. The model runs through ``ulrzoo.inference.ULRModel``, the network every inference path uses. The
results go to `out` (default `<paths.output_dir>/eval/<model>-<model hash>/<data>-<data hash>`): results.json
with an `eval` block (model file and its sha256, data, overrides, data key), the model's `run` identity and the
test metrics, as a run writes them. The model hash is the model file's content (two checkpoints of one run
name never share a folder); the data hash is the resolved data config (folders, label map, splits). A
results.json already in `out` from another model or other data, or one that is not an eval's, is kept:
the eval refuses unless `force=true`.

`degrade_test=NAME` (a `conf/degrade/` name, e.g. `sensor`) makes the test frames with another degradation
than the model's, at the model's LR size: a robustness test (a bicubic-trained model under the native
sensor model). The results record it, and it is part of the data hash.
"""

from __future__ import annotations

import hashlib
import json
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
from ulrzoo.cli import KeyValueArgs, boolean
from ulrzoo.compose import CONF_DIR, compose
from ulrzoo.config import check_overrides
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.errors import CheckpointFormatError, ConfigError
from ulrzoo.identity import MODEL_ROOTS, override_root
from ulrzoo.inference import resolve_device
from ulrzoo.io import atomic_write_json, sha256_file
from ulrzoo.metrics.efficiency import efficiency
from ulrzoo.pipeline import ULRPipeline
from ulrzoo.plan import Plan

ARGS = KeyValueArgs(
    "python -m ulrzoo.eval",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint"},
    optional={"out": ("", "where results.json goes (default <paths.output_dir>/eval/<model>-<hash>/<data>-<hash>)"),
              "device": ("auto", "auto | cpu | cuda[:N]"),
              "force": (False, "overwrite a results.json in out that another model or other data wrote"),
              "degrade_test": ("", "a conf/degrade name: test frames made by it instead of the model's own")},
    types={"force": boolean},
    extra="config overrides choose the dataset: data=sunrgbd data.root=DIR | data=nyuv2 data.root=DIR |\n"
          "  data=folder data.images=DIR data.labels=DIR [data.label_map=nyu40] | data=synthetic",
)


def eval_config(model: LoadedModel, overrides: list[str], degrade_test: str | None = None) -> DictConfig:
    """The config that describes the data for this model: the user's data overrides on the model's own
    pipeline, backbone, image sizes, degradation and depth input (which the overrides cannot change); with
    ``degrade_test``, the data's frames come from that conf/degrade config at the model's LR size."""
    scale = model.run.get("scale", "paper") if model.config is None else model.config["scale"]["name"]
    base = [f"+pipeline={model.pipeline}", f"+seg={model.seg_name}", f"scale={scale}"]
    banned = [o for o in overrides if override_root(o) in MODEL_ROOTS]
    if banned:
        raise ConfigError(f"eval: {banned} would change the model; the degradation and sizes are the model's own "
                          f"(overrides of {', '.join(sorted(MODEL_ROOTS))} are refused)")
    if model.use_depth and not any(o.split("=", 1)[0].lstrip("+") == "data.depth" for o in overrides):
        base.append("data.depth=true")  # an RGB-D model is scored on RGB-D data
    cfg = compose(base + overrides)
    check_overrides(cfg, overrides)  # a `+data.typo=1` is read by nothing: refuse it, naming the nearest keys
    if model.config is not None:  # a run: its exact sizes and degradation
        OmegaConf.set_struct(cfg, False)
        cfg.scale = OmegaConf.create(model.config["scale"])
        cfg.degrade = OmegaConf.create(model.config["degrade"])
    if degrade_test:
        file = CONF_DIR / "degrade" / f"{degrade_test}.yaml"
        if not file.is_file():
            names = sorted(p.stem for p in file.parent.glob("*.yaml"))
            raise ConfigError(f"degrade_test={degrade_test}: no {file}; choose one of {', '.join(names)}")
        node = OmegaConf.load(file)
        node.lr_size = int(cfg.degrade.lr_size)   # the model's frame size
        OmegaConf.set_struct(cfg, False)
        cfg.data.degradation = node
    return cfg


# data keys that change only the speed of a test pass, never its numbers
_SPEED_ONLY = frozenset({"batch_size", "eval_batch_size", "num_workers", "pin_memory", "persistent_workers"})


def data_key(cfg: DictConfig) -> str:
    """The data's identity: sha256 of the resolved data config (dataset, folders, label map, splits, depth),
    with folders as absolute paths (``./x`` and ``/abs/x`` are the same data) and the speed-only keys left out."""
    spec = OmegaConf.to_container(cfg.data, resolve=True)

    def norm(value):
        if isinstance(value, dict):
            return {k: norm(v) for k, v in value.items() if k not in _SPEED_ONLY}
        if isinstance(value, list):
            return [norm(v) for v in value]
        if isinstance(value, str) and ("/" in value or value.startswith(".")) and Path(value).exists():
            return str(Path(value).resolve())
        return value

    return hashlib.sha256(json.dumps(norm(spec), sort_keys=True, default=str).encode()).hexdigest()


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
        results = evaluate(own["ckpt"], overrides, own["out"] or None, own["device"], own["force"],
                           own["degrade_test"] or None)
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
