"""Orchestration of one run: plan -> stages -> data -> parts -> fit -> test on the best checkpoint -> outputs.

A stage (hr_seg, sr_pretrain) goes through the same `execute` as any run, inside the stage cache.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import lightning as L
from filelock import FileLock, Timeout
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

from ulrzoo import __version__
from ulrzoo.config.compose import compose
from ulrzoo.config.identity import EXECUTION_SETTINGS, STAGE_INHERITED_ROOTS, key_roots, stage_run_accepts
from ulrzoo.config.plan import Plan, stage_overrides
from ulrzoo.config.stages import StageRecord, ensure_stage
from ulrzoo.config.validation import ConfigError, validate
from ulrzoo.core.io import atomic_torch_save, atomic_write_bytes, atomic_write_json, atomic_write_text, safe_torch_load
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model_file import run_identity, run_weights_file
from ulrzoo.inference.parts import build_sr_part, instantiate_part
from ulrzoo.metrics.efficiency import efficiency
from ulrzoo.metrics.semantic import SegMetrics
from ulrzoo.models.afe import SegmenterFeatures
from ulrzoo.train.callbacks import AtomicCheckpointIO, SampleGrid
from ulrzoo.train.loggers import finish_wandb, make_loggers
from ulrzoo.train.module import ULRPipeline
from ulrzoo.train.summary import format_summary

log = logging.getLogger(__name__)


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


def resolve_stages(cfg: DictConfig, overrides: list[str], plan: Plan | None = None) -> dict[str, StageRecord]:
    """Train (or reuse) the stages this pipeline takes parts from (the plan's ``stage_parts``)."""
    plan = plan or Plan.from_config(cfg, overrides)
    return {part: ensure_stage(stage, overrides, cfg.paths.cache_dir, train=execute, retrain=bool(cfg.stage.retrain),
                               needed_by=f"{cfg.pipeline.name} for {part}")
            for part, stage in plan.stage_parts.items()}


def build_module(cfg: DictConfig, stages: dict[str, StageRecord], plan: Plan | None = None) -> ULRPipeline:
    """The LightningModule of a run: the parts the plan names, loaded from their stages."""
    plan = plan or Plan.from_config(cfg)
    sr, sr_in = build_sr_part(cfg)
    if plan.parts["sr"].source == "stage":
        _load_part(sr, "sr", stages["sr"])
    seg = instantiate_part(cfg.seg) if plan.builds("seg") else None
    if plan.builds("seg") and plan.parts["seg"].source == "stage":
        _load_part(seg, "seg", stages["seg"])
    afe = None
    if plan.builds("afe") and plan.parts["afe"].source == "stage":   # afe=hr_seg: the stage's segmenter, frozen
        afe = SegmenterFeatures(instantiate_part(cfg.seg), from_stage=plan.parts["afe"].stage)
        _load_part(afe.segmenter, "seg", stages["afe"])
    elif plan.builds("afe"):
        afe = instantiate_part(cfg.afe)
    # pipeline=ours_distilled: the teacher stage's whole model (its weights.pt carries its own config), frozen
    teacher = load_checkpoint(stages["teacher"].weights).model if plan.builds("teacher") else None
    return ULRPipeline(
        sr=sr, seg=seg, recipe=plan.recipe,
        disc=instantiate_part(cfg.disc) if plan.builds("disc") else None,
        afe=afe,
        sr_in_size=sr_in, num_classes=int(cfg.num_classes), ignore_index=int(cfg.ignore_index),
        count_background=bool(cfg.count_background), optimizer=instantiate(cfg.optim), use_depth=plan.use_depth,
        test_metric_args=dict(lpips_weights=cfg.metrics.lpips_weights, fid_weights=cfg.metrics.fid_weights),
        out_size=int(cfg.scale.hr),   # label maps at HR also when the SR image is smaller (sr=rrdb_native)
        teacher=teacher, kd_temperature=float(cfg.pipeline.get("kd_temperature", 1.0)),
    )


def make_trainer(cfg: DictConfig, run_dir: Path, label: str, loggers) -> tuple[L.Trainer, dict]:
    """The Trainer and its callbacks (``conf/trainer``, ``conf/callbacks``), built by instantiate."""
    c = cfg.callbacks
    checkpoints = str(run_dir / "checkpoints")
    callbacks = {"checkpoint": instantiate(c.checkpoint, dirpath=checkpoints),  # best before last: their order
                 "last_checkpoint": instantiate(c.last_checkpoint, dirpath=checkpoints),
                 "rng_state": instantiate(c.rng_state),
                 "samples": instantiate(c.samples) if c.get("samples") else SampleGrid(rows=0)}
    if c.get("progress_bar") and cfg.trainer.get("enable_progress_bar", True):
        callbacks["progress_bar"] = instantiate(c.progress_bar, label=label)
    extra = {}
    if int(cfg.trainer.get("devices", 1) or 1) > 1 and cfg.trainer.get("strategy") in (None, "auto"):
        extra["strategy"] = "ddp_find_unused_parameters_true"  # frozen parts and the discriminator skip some steps
    trainer = instantiate(cfg.trainer, **extra, default_root_dir=str(run_dir), logger=loggers,
                          callbacks=list(callbacks.values()), plugins=[AtomicCheckpointIO()])
    return trainer, callbacks


def location_prior_scores(cfg: DictConfig, datamodule) -> dict:
    """The baseline every model must beat: the most frequent training class at each pixel, on the test split."""
    prior = datamodule.location_prior()
    # every test image in this process (rank 0 alone under DDP): no share, and no all-gather at compute
    metric = SegMetrics(int(cfg.num_classes), int(cfg.ignore_index), bool(cfg.count_background),
                        sync_on_compute=False)
    for batch in datamodule.whole_split_dataloader("test"):
        label = batch["label"]
        metric.update(prior.expand_as(label), label)
    m = metric.compute()
    return {k: m[k] for k in ("mIoU", "mAcc", "per_class_iou", "pixel_acc")}


def _first_test_batch(module: ULRPipeline, datamodule):
    batch = next(iter(datamodule.whole_split_dataloader("test")))
    depth = module._depth(batch)
    return module._input(batch)[:1], None if depth is None else depth[:1]


# Set by launchers (Lightning's DDP, torchrun, srun) in each process of a distributed run; a non-zero one marks
# a process started for another rank: it reruns the command while the first process holds the run lock.
_RANK_VARIABLES = ("RANK", "LOCAL_RANK", "NODE_RANK", "GROUP_RANK", "SLURM_PROCID", "JSM_NAMESPACE_RANK")


def _first_process() -> bool:
    return all(os.environ.get(k, "0").strip() in ("", "0") for k in _RANK_VARIABLES)


@contextmanager
def run_lock(run_dir: Path) -> Iterator[bool]:
    """Hold ``<run_dir>.run.lock`` (beside the folder, as the stage locks are) while a run trains and tests,
    so a second identical command waits, then finds results.json and reuses it. Yields whether it waited.

    Only the first process of a DDP run takes it: the other ranks are its own children, rerunning the command.
    """
    if not _first_process():
        yield False
        return
    path = run_dir.parent / f"{run_dir.name}.run.lock"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(path))
        try:
            lock.acquire(timeout=0)
            waited = False
        except Timeout:
            log.info(f"run {run_dir}: another command is running it (it holds {path}); waiting for it to "
                     "finish")
            lock.acquire()
            waited = True
    except OSError as err:
        raise ConfigError(f"cannot create the run lock {path} ({err.strerror or err}): make {path.parent} writable, "
                          "or put the runs elsewhere with paths.output_dir (stages: paths.cache_dir)") from None
    try:
        yield waited
    finally:
        lock.release()


def execution_of(trainer: L.Trainer) -> dict:
    """The settings outside the run's identity that its numbers depend on, as Lightning resolved them
    (results.json's ``execution``; ``identity.EXECUTION_SETTINGS`` says which ones a reuse compares)."""
    return {"world_size": int(trainer.world_size), "devices": int(trainer.num_devices),
            "num_nodes": int(trainer.num_nodes), "precision": str(trainer.precision),
            "accelerator": type(trainer.accelerator).__name__.removesuffix("Accelerator").lower()}


# Lightning's short precision names and the full ones it resolves them to.
_PRECISION_ALIASES = {"16": "16-mixed", "bf16": "bf16-mixed", "32": "32-true", "64": "64-true"}


def _as_configured(settings: dict) -> dict:
    """The execution read from the settings alone, for a Trainer this machine cannot build (a GPU run's folder
    read on a CPU machine): "auto" or -1 devices are unknown (None), and an unknown value is not compared."""
    devices, count = settings.get("devices", 1), None
    if isinstance(devices, (list, tuple)):
        count = len(devices)
    elif str(devices).strip().isdigit():
        count = int(str(devices).strip())
    nodes = int(settings.get("num_nodes", 1) or 1)
    precision = str(settings.get("precision", "32-true"))
    return {"world_size": None if count is None else count * nodes, "devices": count, "num_nodes": nodes,
            "precision": _PRECISION_ALIASES.get(precision, precision), "accelerator": settings.get("accelerator")}


def requested_execution(trainer_cfg) -> dict:
    """What these trainer settings resolve to on this machine ("auto" devices, 32 -> "32-true"): Lightning's
    own resolution, through a Trainer that is built and never run."""
    if isinstance(trainer_cfg, DictConfig):
        trainer_cfg = OmegaConf.to_container(trainer_cfg, resolve=True)
    kwargs = {k: trainer_cfg[k] for k in ("accelerator", "devices", "num_nodes", "precision") if k in trainer_cfg}
    rank_zero_log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    level = rank_zero_log.level
    rank_zero_log.setLevel(logging.WARNING)  # its "GPU available..." lines belong to the real Trainer
    try:
        probe = L.Trainer(**kwargs, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                          enable_model_summary=False)
    except Exception:  # Lightning raises several types for settings this machine cannot run
        return _as_configured(kwargs)
    finally:
        rank_zero_log.setLevel(level)
    return execution_of(probe)


def _made_with(results: dict, run_dir: Path) -> dict | None:
    """How a finished result was made: its record, or for a results.json older than the record, what the
    trainer settings of its config.yaml resolve to; None when neither says."""
    if results.get("execution"):
        return results["execution"]
    config = run_dir / "config.yaml"
    if config.is_file():
        trainer = OmegaConf.load(config).get("trainer")
        if trainer is not None:
            return requested_execution(trainer)
    return None


def _describe(execution: dict) -> str:
    n = execution.get("world_size")
    return f"{n} process{'' if n == 1 else 'es'} at precision {execution.get('precision')}"


_SETTING_WORDS = {"world_size": "the process count", "precision": "the precision"}


def check_same_execution(made: dict | None, asked: dict, results_path: Path, elsewhere: str = "paths.output_dir") -> None:
    """Refuse to reuse (or, by running, overwrite) a result made with other number-changing settings."""
    if made is None:
        return
    differ = [k for k in EXECUTION_SETTINGS
              if made.get(k) is not None and asked.get(k) is not None and made[k] != asked[k]]
    if differ:
        what = " and ".join(f"{_SETTING_WORDS[k]} ({EXECUTION_SETTINGS[k]})" for k in differ)
        raise ConfigError(
            f"{results_path} was made with {_describe(made)}; this run asks for {_describe(asked)}. {what[0].upper()}"
            f"{what[1:]} {'is' if len(differ) == 1 else 'are'} not part of the run-folder name but change"
            f"{'s' if len(differ) == 1 else ''} the numbers, so that result is neither reused nor overwritten: run "
            f"with its settings to reuse it, add retrain=true to replace it, or set {elsewhere} to another folder to "
            "keep both")


def _finished(cfg: DictConfig, run_dir: Path, waited: bool, trainer_cfg=None) -> dict | None:
    """The results of a run finished in ``run_dir`` (marked ``reused``), or None when it must run here."""
    results_path = run_dir / "results.json"
    if cfg.retrain or not results_path.exists():
        if waited and not cfg.retrain:
            log.info(f"run {run_dir}: the other command left no results.json (it failed or was stopped); "
                     "running it here")
        return None
    results = json.loads(results_path.read_text())
    check_same_execution(_made_with(results, run_dir),
                         requested_execution(cfg.trainer if trainer_cfg is None else trainer_cfg), results_path)
    if waited:
        log.info(f"run {run_dir}: the other command finished it; reusing the results it wrote")
    return {**results, "reused": True}


def execute(cfg: DictConfig, run_dir: str | Path, overrides: list[str] | None = None) -> dict:
    """Run one pipeline (or stage) into `run_dir`, under its run lock; returns the results that results.json
    holds (a finished run's own, marked ``reused``, when results.json exists and retrain is false)."""
    plan = validate(cfg, overrides or [])
    run_dir = Path(run_dir)
    with run_lock(run_dir) as waited:
        finished = _finished(cfg, run_dir, waited)
        if finished is not None:
            return finished
        return _run(cfg, run_dir, overrides or [], plan)


def _run(cfg: DictConfig, run_dir: Path, overrides: list[str], plan: Plan) -> dict:
    results_path = run_dir / "results.json"
    t_start = time.perf_counter()
    stages = resolve_stages(cfg, overrides or [], plan)
    t_stages = time.perf_counter() - t_start

    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = instantiate(cfg.data)
    module = build_module(cfg, stages, plan)
    p = cfg.pipeline
    label = f"{'stage ' if p.is_stage else ''}{p.name}" + ("" if p.is_stage else f" × {cfg.seg.name}")
    loggers = make_loggers(cfg, run_dir, group=f"stages-{cfg.scale.name}" if p.is_stage else None)
    try:
        trainer, callbacks = make_trainer(cfg, run_dir, label, loggers)
        ckpt, last_ckpt = callbacks["checkpoint"], callbacks["last_checkpoint"]
        t0 = time.perf_counter()
        trained = plan.trains and int(p.max_epochs) > 0
        try:  # before any training: a split smaller than the process count would hang the evaluation
            datamodule.check_eval_shares(trainer.world_size, ("val", "test") if trained else ("test",))
        except ValueError as err:
            raise ConfigError(str(err)) from None
        best = None
        if trained:
            last = run_dir / "checkpoints" / "last.ckpt"
            trainer.fit(module, datamodule=datamodule, ckpt_path=str(last) if last.exists() else None)
            best = ckpt.best_model_path or last_ckpt.last_model_path or (str(last) if last.exists() else None)
            if best:
                module.load_state_dict(module.with_frozen_parts(safe_torch_load(best)["state_dict"]))
        t_fit = time.perf_counter() - t0

        t0 = time.perf_counter()
        trainer.test(module, datamodule=datamodule, verbose=False)
        test = {**module.test_results, "class_names": list(CLASS_NAMES), "scored_image": plan.scored_image}
        t_test = time.perf_counter() - t0
        if not trainer.is_global_zero:
            return {"test": test}
        prior = location_prior_scores(cfg, datamodule) if module.seg is not None else None
        weights_path = atomic_torch_save(run_dir / "weights.pt",
                                        run_weights_file(module.export_weights(), cfg, overrides))
        x, depth = _first_test_batch(module, datamodule)
        cost = efficiency(module.model, x, depth, trainer.strategy.root_device)
        grid, samples = callbacks["samples"].save(run_dir, with_sr=module.scores_sr)
        results = {
            "run": {**run_identity(cfg, overrides), "dir": str(run_dir), "ulrzoo_version": __version__},
            "execution": execution_of(trainer),
            "test": test,
            "val": {"monitor": module.recipe.monitor,
                    "best": None if ckpt.best_model_score is None else float(ckpt.best_model_score)},
            "prior": prior,
            "stages": {part: r.to_dict() for part, r in stages.items()},
            "checkpoints": {"best": best, "last": last_ckpt.last_model_path or None, "weights": str(weights_path)},
            "params": cost.pop("params"),
            "efficiency": cost,
            "qualitative": grid,
            "samples": samples,
            "wall_seconds": {"stages": round(t_stages, 2), "fit": round(t_fit, 2), "test": round(t_test, 2),
                             "total": round(time.perf_counter() - t_start, 2)},
        }
        atomic_write_json(results_path, results)  # written last: its presence means the run finished
        return json.loads(results_path.read_text())
    finally:
        finish_wandb()


def stage_as_run(cfg: DictConfig, run_dir: str | Path, overrides: list[str]) -> dict:
    """A stage asked for by name (PP-384 is the HR stage tested on HR input): trained in, or reused from, the
    stage cache exactly as for the runs that need it, so a sweep trains it once; the run folder shows it
    (results.json, config.yaml, samples, grid; the weights stay in the cache, results.json points to them)."""
    run_dir = Path(run_dir)
    own = key_roots(cfg.pipeline.key_parts)   # its own recipe's settings (pipeline.weights.*) are in its key
    ignored = [o for o in overrides if not stage_run_accepts(o, cfg.pipeline.name, own)]
    if ignored:
        raise ConfigError(f"{ignored}: a stage run ({cfg.pipeline.name}) takes only the overrides its cache key "
                          f"covers ({', '.join(sorted(STAGE_INHERITED_ROOTS | own))}); e.g. "
                          f"scale.epochs.{cfg.pipeline.name}=N sets its length")
    with run_lock(run_dir) as waited:
        # the stage trains with its own trainer settings (one device: plan.stage_overrides), so a result is
        # judged against those, not against the devices the command asked for
        stage_trainer = compose(stage_overrides(overrides, cfg.pipeline.name, own)).trainer
        finished = _finished(cfg, run_dir, waited, stage_trainer)
        if finished is not None:
            return finished
        return _show_stage(cfg, run_dir, overrides, stage_trainer, own)


def _show_stage(cfg: DictConfig, run_dir: Path, overrides: list[str], stage_trainer, own: frozenset[str]) -> dict:
    record = ensure_stage(cfg.pipeline.name, overrides, cfg.paths.cache_dir, train=execute,
                          retrain=bool(cfg.retrain or cfg.stage.retrain), needed_by="this run", own_roots=own)
    source = Path(record.dir)
    results = json.loads((source / "results.json").read_text())
    if record.status == "reused":  # the stage key leaves the trainer out: a cached stage may be made otherwise
        check_same_execution(_made_with(results, source), requested_execution(stage_trainer),
                             source / "results.json", elsewhere="paths.cache_dir")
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
    validate(cfg, overrides)
    results = (stage_as_run if cfg.pipeline.is_stage else execute)(cfg, run_dir, overrides)
    if "run" in results:  # rank 0 (other DDP ranks return only their test share)
        print(format_summary(results), flush=True)
    return results
