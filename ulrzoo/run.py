"""Orchestration of one run: stages -> data -> parts -> fit -> test on the best checkpoint -> outputs.

A stage (hr_seg, sr_pretrain) goes through the same `execute` as any run, inside the stage cache.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf
from PIL import Image
from torch import nn

from ulrzoo import __version__
from ulrzoo.callbacks import AtomicCheckpointIO, GridLogger, LabelledProgressBar
from ulrzoo.checkpoint import build_sr_part, instantiate_part, run_identity, run_weights_file
from ulrzoo.config import ConfigError, validate
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.io import atomic_torch_save, atomic_write_bytes, atomic_write_json, atomic_write_text, safe_torch_load
from ulrzoo.loggers import finish_wandb, make_loggers
from ulrzoo.metrics.efficiency import count_parameters, flops_per_image, time_inference
from ulrzoo.metrics.semantic import SegMetrics
from ulrzoo.pipeline import Recipe, ULRPipeline
from ulrzoo.stages import INHERITED_ROOTS, STAGE_FOR_PART, StageRecord, ensure_stage, override_root
from ulrzoo.summary import format_summary

build = instantiate_part  # a config part -> its object, without the framework-only keys


def _load_part(part: nn.Module, name: str, record: StageRecord) -> None:
    state = safe_torch_load(record.weights)
    if name not in state:
        raise KeyError(f"{record.weights} has no '{name}' weights (keys: {sorted(state)}); "
                       f"retrain the stage with stage.retrain=true")
    try:
        part.load_state_dict(state[name], strict=True)
    except RuntimeError as err:
        raise RuntimeError(f"the {name} weights of stage {record.name} ({record.weights}) do not fit this "
                           f"model: {err}") from err


def resolve_stages(cfg: DictConfig, overrides: list[str]) -> dict[str, StageRecord]:
    """Train (or reuse) the stages this pipeline takes parts from."""
    records = {}
    for part, stage in STAGE_FOR_PART.items():
        if cfg.pipeline[f"{part}_from"] == "stage":
            records[part] = ensure_stage(stage, overrides, cfg.paths.cache_dir, train=execute,
                                         retrain=bool(cfg.stage.retrain), needed_by=f"{cfg.pipeline.name} for {part}")
    return records


def build_module(cfg: DictConfig, stages: dict[str, StageRecord]) -> ULRPipeline:
    p = cfg.pipeline
    sr, sr_in = build_sr_part(cfg)
    if p.sr_from == "stage":
        _load_part(sr, "sr", stages["sr"])
    seg = None if p.seg_from == "none" else build(cfg.seg)
    if p.seg_from == "stage":
        _load_part(seg, "seg", stages["seg"])
    recipe = Recipe.from_config(p)
    uses_afe = any(k in recipe.sr_weights for k in ("fea", "percep"))
    return ULRPipeline(
        sr=sr, seg=seg, recipe=recipe,
        disc=build(cfg.disc) if "adv" in recipe.sr_weights else None,
        afe=build(cfg.afe) if uses_afe else None,
        sr_in_size=sr_in, num_classes=int(cfg.num_classes), ignore_index=int(cfg.ignore_index),
        count_background=bool(cfg.count_background), lr=float(cfg.optim.lr), betas=tuple(cfg.optim.betas),
        weight_decay=float(cfg.optim.weight_decay), grid_rows=int(cfg.grid_rows),
        use_depth=bool(cfg.data.get("depth", False)) and seg is not None,
        test_metric_args=dict(lpips_weights=cfg.metrics.lpips_weights, fid_weights=cfg.metrics.fid_weights),
    )


def make_trainer(cfg: DictConfig, run_dir: Path, label: str, recipe: Recipe, loggers) -> tuple[L.Trainer, ModelCheckpoint]:
    ckpt = ModelCheckpoint(
        dirpath=str(run_dir / "checkpoints"), filename="best", monitor=recipe.monitor, mode="max",
        save_top_k=1, save_last=True, every_n_train_steps=cfg.checkpoint.every_n_train_steps,
    )
    args = OmegaConf.to_container(cfg.trainer, resolve=True)
    if int(args.get("devices", 1) or 1) > 1 and args.get("strategy") in (None, "auto"):
        args["strategy"] = "ddp_find_unused_parameters_true"  # frozen parts and the discriminator skip some steps
    callbacks = [ckpt] + ([LabelledProgressBar(label)] if args.get("enable_progress_bar", True) else [])
    if cfg.logger.wandb.log_images and (cfg.logger.wandb.enabled or cfg.logger.tensorboard):
        callbacks.append(GridLogger())
    trainer = L.Trainer(**args, default_root_dir=str(run_dir), logger=loggers, callbacks=callbacks,
                        plugins=[AtomicCheckpointIO()])
    return trainer, ckpt


def location_prior_scores(cfg: DictConfig, datamodule) -> dict:
    """The baseline every model must beat: the most frequent training class at each pixel, on the test split."""
    prior = datamodule.location_prior()
    metric = SegMetrics(int(cfg.num_classes), int(cfg.ignore_index), bool(cfg.count_background))
    for batch in datamodule.test_dataloader():
        label = batch["label"]
        metric.update(prior.expand_as(label), label)
    m = metric.compute()
    return {k: m[k] for k in ("mIoU", "mAcc", "per_class_iou", "pixel_acc")}


def _save_samples(samples: dict | None, path: Path, with_sr: bool) -> str | None:
    """The first test images as uint8 arrays (names, lr, sr, pred, label): what the report's qualitative grid shows.

    ``sr`` is left out when the pipeline has no SR step (the HR stage segments the HR image itself)."""
    if samples is None:
        return None
    import io

    def u8(image: torch.Tensor):
        return (image.float().clamp(0, 1) * 255).round().to(torch.uint8).numpy()

    arrays = {"names": np.asarray(samples["names"], dtype=str), "lr": u8(samples["lr"]),
              "pred": samples["pred"].to(torch.uint8).numpy(), "label": samples["gt"].clamp(0, 255).to(torch.uint8).numpy()}
    if with_sr:
        arrays["sr"] = u8(samples["sr"])
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    return str(path)


def _save_grid(grid, path: Path) -> str | None:
    if grid is None:
        return None
    import io

    buf = io.BytesIO()
    Image.fromarray(grid).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
    return str(path)


SCORED_IMAGE = {  # what the image metrics (PSNR, SSIM, LPIPS, FID, MPICD) score against the HR image
    "identity": None,
    "bicubic": "the bicubic upsampling of the LR input (no SR network)",
    "init": "the SR network's output",
    "stage": "the SR network's output",
}


def efficiency(module: ULRPipeline, datamodule, device: torch.device) -> dict:
    """Inference seconds per image (batch 1, LR -> HR logits, median after warm-up), FLOPs and parameters."""
    batch = next(iter(datamodule.test_dataloader()))
    x = module._input(batch)[:1].to(device)
    depth = module._depth(batch)
    depth = None if depth is None else depth[:1].to(device)
    module.eval().to(device)
    run = lambda inp: module(inp, depth)  # noqa: E731
    deploy = [m for m in (module.sr, module.seg) if m is not None]
    return {
        "seconds_per_image": time_inference(run, x, warmup=2, repeats=5, device=device)["median_s"],
        "flops_per_image": flops_per_image(run, x),
        "params": {k: sum(count_parameters(m)[k] for m in deploy) for k in ("total", "trainable")},
        "device": str(device),
    }


def execute(cfg: DictConfig, run_dir: str | Path, overrides: list[str] | None = None) -> dict:
    """Run one pipeline (or stage) into `run_dir`; returns the results that results.json holds."""
    validate(cfg)
    run_dir = Path(run_dir)
    results_path = run_dir / "results.json"
    if results_path.exists() and not cfg.retrain:
        results = json.loads(results_path.read_text())
        results["reused"] = True
        return results

    t_start = time.perf_counter()
    stages = resolve_stages(cfg, overrides or [])
    t_stages = time.perf_counter() - t_start

    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = instantiate(cfg.data)
    module = build_module(cfg, stages)
    p = cfg.pipeline
    label = f"{'stage ' if p.is_stage else ''}{p.name}" + ("" if p.is_stage else f" × {cfg.seg.name}")
    loggers = make_loggers(cfg, run_dir, group=f"stages-{cfg.scale.name}" if p.is_stage else None)
    try:
        trainer, ckpt = make_trainer(cfg, run_dir, label, module.recipe, loggers)
        t0 = time.perf_counter()
        trained = bool(module.recipe.train) and int(p.max_epochs) > 0
        best = None
        if trained:
            last = run_dir / "checkpoints" / "last.ckpt"
            trainer.fit(module, datamodule=datamodule, ckpt_path=str(last) if last.exists() else None)
            best = ckpt.best_model_path or ckpt.last_model_path or (str(last) if last.exists() else None)
            if best:
                module.load_state_dict(module.with_frozen_extractor(safe_torch_load(best)["state_dict"]))
        t_fit = time.perf_counter() - t0

        t0 = time.perf_counter()
        trainer.test(module, datamodule=datamodule, verbose=False)
        test = {**module.test_results, "class_names": list(CLASS_NAMES), "scored_image": SCORED_IMAGE[p.sr_from]}
        t_test = time.perf_counter() - t0
        prior = location_prior_scores(cfg, datamodule) if module.seg is not None else None

        if not trainer.is_global_zero:
            return {"test": test}
        weights_path = atomic_torch_save(run_dir / "weights.pt",
                                        run_weights_file(module.export_weights(), cfg, overrides))
        cost = efficiency(module, datamodule, trainer.strategy.root_device)
        results = {
            "run": {**run_identity(cfg, overrides), "dir": str(run_dir), "ulrzoo_version": __version__},
            "test": test,
            "val": {"monitor": module.recipe.monitor,
                    "best": None if ckpt.best_model_score is None else float(ckpt.best_model_score)},
            "prior": prior,
            "stages": {part: r.to_dict() for part, r in stages.items()},
            "checkpoints": {"best": best, "last": ckpt.last_model_path or None, "weights": str(weights_path)},
            "params": cost.pop("params"),
            "efficiency": cost,
            "qualitative": _save_grid(module.last_grid, run_dir / "qualitative.png"),
            "samples": _save_samples(module.last_samples, run_dir / "samples.npz", module.scores_sr),
            "wall_seconds": {"stages": round(t_stages, 2), "fit": round(t_fit, 2), "test": round(t_test, 2),
                             "total": round(time.perf_counter() - t_start, 2)},
        }
        atomic_write_json(results_path, results)  # written last: its presence means the run finished
        return json.loads(results_path.read_text())
    finally:
        finish_wandb()


# Overrides a run of a stage by name may carry besides the inherited ones: they do not change what trains.
_STAGE_RUN_EXTRAS = {"zoo", "sweep", "retrain", "stage", "hydra", "grid_rows"}


def stage_as_run(cfg: DictConfig, run_dir: str | Path, overrides: list[str]) -> dict:
    """A stage asked for by name (PP-384 is the HR stage tested on HR input): trained in, or reused from, the
    stage cache exactly as for the runs that need it, so a sweep trains it once; the run folder shows it
    (results.json, config.yaml, samples, grid; the weights stay in the cache, results.json points to them)."""
    run_dir = Path(run_dir)
    if (run_dir / "results.json").exists() and not cfg.retrain:
        return {**json.loads((run_dir / "results.json").read_text()), "reused": True}
    ignored = [o for o in overrides if override_root(o) not in INHERITED_ROOTS | _STAGE_RUN_EXTRAS
               and o.lstrip("+") != f"pipeline={cfg.pipeline.name}"]
    if ignored:
        raise ConfigError(f"{ignored}: a stage run ({cfg.pipeline.name}) takes only the overrides its cache key "
                          f"covers ({', '.join(sorted(INHERITED_ROOTS))}); e.g. scale.epochs.{cfg.pipeline.name}=N "
                          "sets its length")
    record = ensure_stage(cfg.pipeline.name, overrides, cfg.paths.cache_dir, train=execute,
                          retrain=bool(cfg.retrain or cfg.stage.retrain), needed_by="this run")
    source = Path(record.dir)
    results = json.loads((source / "results.json").read_text())
    for key, name in (("config", "config.yaml"), ("samples", "samples.npz"), ("qualitative", "qualitative.png")):
        if (source / name).is_file():
            atomic_write_bytes(run_dir / name, (source / name).read_bytes())
            if key in results:
                results[key] = str(run_dir / name)
    results.update(run={**run_identity(cfg, overrides), "dir": str(run_dir), "ulrzoo_version": __version__},
                   stage=record.to_dict())
    atomic_write_json(run_dir / "results.json", results)
    return results


def main(cfg: DictConfig, overrides: list[str], run_dir: str | Path) -> dict:
    """The CLI's run: execute (a stage through its cache) and print the one-screen summary (its last line
    names results.json)."""
    validate(cfg)
    results = (stage_as_run if cfg.pipeline.is_stage else execute)(cfg, run_dir, overrides)
    if "run" in results:  # rank 0 (other DDP ranks return only their test share)
        print(format_summary(results), flush=True)
    return results

