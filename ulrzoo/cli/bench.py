"""`ulrzoo bench [key=value ...]`: training images/s, inference ms/image, and the framework's overhead.

For FJL with DeepLab and with SAM, at the quick and the paper scale, on this machine:
  - inference: batch 1, eval mode, LR image -> HR logits, median over repeats after a warm-up;
  - training: the same prebuilt batch for every step (no data loading), images/s after a warm-up;
  - overhead: Lightning + ulrzoo's recipe code against a bare PyTorch loop doing the same
    computation on the same parts, measured in one process as a ratio of per-step times.
Weights are random (timing does not depend on them); nothing is downloaded. Instead of that, one of:
  backbones=true   each segmentation backbone at paper scale (params, CPU forward at 384x384)
  sam_ratios=true  SAM vit_b/l/h at 384 and vit_b at 1024 internally against DeepLab (time, FLOPs)
  deploy=true      every backend x precision at batch 1 (ms/frame, frames/s, GFLOP, ratio to eager fp32):
                   ulrzoo bench deploy=true ckpt=RUN threads=1 out=DIR scales=quick
  where=true       where a Lightning training step's time goes (cProfile, by package)
  gpu=true         the GPU check (ulrzoo.cli.bench_gpu): paper-scale Ours and the native model at fp32 / bf16,
                   one training step of Ours with its peak memory, Table 3's GPU-hours, the CUDA forward test;
                   device=cpu scale=quick checks its structure on a CPU
  `ulrzoo bench loader root=DIR ...`: how fast the training loader feeds a prepared cache (its own --help).
"""

from __future__ import annotations

import cProfile
import os
import platform
import pstats
import shlex
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from torch.utils.data import DataLoader, Dataset

from ulrzoo.cli.args import KeyValueArgs, boolean, run_main, translate_old_flags
from ulrzoo.config.compose import choices
from ulrzoo.config.identity import in_identity, override_key
from ulrzoo.config.validation import compose, unwritable
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.core.io import atomic_write_json
from ulrzoo.data.degrade import resize
from ulrzoo.deploy.formats import FORMATS, EagerRunner, export_file, load_runner
from ulrzoo.deploy.frame_model import FrameModel, frame_model
from ulrzoo.deploy.parity import compare, load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import ULRModel, upsample_input
from ulrzoo.inference.parts import build_sr_part, instantiate_part
from ulrzoo.metrics.efficiency import flops_per_image
from ulrzoo.models.disc import Discriminator
from ulrzoo.report.deploy import lead_rows, lead_text
from ulrzoo.train import losses
from ulrzoo.train.run import build_module
from ulrzoo.zoo.registry import get_entry


class _Repeat(Dataset):
    """One sample repeated: the loader costs nothing, so only the step is timed."""

    def __init__(self, sample: dict, n: int) -> None:
        self.sample, self.n = sample, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        return self.sample


class _StepTimer(L.Callback):
    def __init__(self) -> None:
        self.times: list[float] = []

    def on_train_batch_start(self, *args) -> None:
        self._t = time.perf_counter()

    def on_train_batch_end(self, *args) -> None:
        self.times.append(time.perf_counter() - self._t)


def training_module(pipeline: str, seg: str, scale: str, *extra: str):
    """(config, ULRPipeline) with the generator and the segmenter built fresh instead of from their stages."""
    cfg = compose([f"+pipeline={pipeline}", f"+seg={seg}", f"scale={scale}", "pipeline.sr_from=init",
                   "pipeline.seg_from=init", "logger.wandb.enabled=false", *extra])
    return cfg, build_module(cfg, stages={})


def training_sample(cfg) -> dict:
    hr_size, lr_size = int(cfg.scale.hr), int(cfg.degrade.lr_size)
    g = torch.Generator().manual_seed(0)
    hr = torch.rand(3, hr_size, hr_size, generator=g)
    return {"hr": hr, "lr": resize(hr, lr_size, "bicubic").clamp(0, 1),
            "label": torch.randint(0, int(cfg.num_classes), (hr_size, hr_size), generator=g), "name": "bench"}


def stacked(sample: dict, batch_size: int) -> dict:
    """A batch of ``batch_size`` copies of one sample, as the loader would collate it."""
    return {k: (torch.stack([v] * batch_size) if torch.is_tensor(v) else [v] * batch_size) for k, v in sample.items()}


def bare_step(module, batch: dict, opt_g, opt_d) -> None:
    """The same computation as ULRPipeline.training_step for FJL/Ours, in plain PyTorch."""
    lr, hr, label = batch["lr"], batch["hr"], batch["label"]
    sr = module.sr(upsample_input(lr, module.sr_in_size))
    logits = module.seg(sr)
    w, a = module.recipe.sr_weights, module.recipe.alpha
    with torch.no_grad():
        f_real = module.afe(hr)
    cond = torch.softmax(logits, 1) if module.disc.num_classes else None
    module.disc.requires_grad_(False)
    g_loss = (1 - a) * (w["l2"] * torch.mean((sr - hr) ** 2)
                        + w["fea"] * losses.feature_loss(f_real, module.afe(sr))
                        + w["adv"] * losses.generator_adv_loss(module.disc(sr, cond))) \
        + a * torch.nn.functional.cross_entropy(logits, label, ignore_index=module.ignore_index)
    opt_g.zero_grad(set_to_none=True)
    g_loss.backward()
    opt_g.step()
    module.disc.requires_grad_(True)
    real_cond = Discriminator.one_hot(label, module.num_classes, module.ignore_index) if cond is not None else None
    d_loss = losses.discriminator_loss(module.disc(hr, real_cond),
                                       module.disc(sr.detach(), None if cond is None else cond.detach()))
    opt_d.zero_grad(set_to_none=True)
    d_loss.backward()
    opt_d.step()


def _trainer(steps: int, callbacks: list) -> L.Trainer:
    return L.Trainer(max_steps=2 * steps, accelerator="cpu", logger=False, enable_checkpointing=False,
                     enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0, callbacks=callbacks)


def measure(pipeline: str, seg: str, scale: str, batch_size: int, steps: int, warmup: int, repeats: int,
            rounds: int = 2) -> dict:
    torch.manual_seed(0)
    cfg, module = training_module(pipeline, seg, scale)
    sample = training_sample(cfg)
    batch = stacked(sample, batch_size)

    module.eval()
    lr1 = batch["lr"][:1]
    with torch.no_grad():
        for _ in range(warmup):
            module(lr1)
        inf = []
        for _ in range(repeats):
            t = time.perf_counter()
            module(lr1)
            inf.append(time.perf_counter() - t)

    module.train()
    loader = DataLoader(_Repeat(sample, batch_size * (warmup + steps)), batch_size=batch_size)
    bare, framework, ratios = [], [], []
    for _ in range(rounds):  # alternate the two loops so that neither gains from running second
        opt_g, opt_d = module.configure_optimizers()
        round_bare = []
        for i in range(warmup + steps):
            t = time.perf_counter()
            bare_step(module, batch, opt_g, opt_d)
            if i >= warmup:
                round_bare.append(time.perf_counter() - t)
        timer = _StepTimer()
        _trainer(warmup + steps, [timer]).fit(module, train_dataloaders=loader)
        bare += round_bare
        framework += timer.times[warmup:]
        ratios.append(statistics.median(timer.times[warmup:]) / statistics.median(round_bare))
    step_bare, step_fw = statistics.median(bare), statistics.median(framework)
    return {"pipeline": pipeline, "seg": seg, "scale": scale, "batch": batch_size, "hr": int(cfg.scale.hr),
            "infer_ms": 1000 * statistics.median(inf), "train_img_s": batch_size / step_fw,
            "bare_img_s": batch_size / step_bare, "overhead": step_fw / step_bare,
            "overhead_rounds": (min(ratios), max(ratios)),
            "params_m": sum(p.numel() for part in (module.sr, module.seg) for p in part.parameters()) / 1e6}


# Where a profiled Lightning step spends its time, by the file each function lives in (cProfile's own time).
TIME_GROUPS = (("Lightning", ("/lightning/", "/lightning_fabric/", "/lightning_utilities/")),
               ("torchmetrics", ("/torchmetrics/",)), ("ulrzoo (Python)", ("/ulrzoo/",)),
               ("torch (Python)", ("/torch/",)))


def where_time_goes(pipeline: str, seg: str, scale: str, batch_size: int, steps: int) -> dict:
    """ms per Lightning training step in each of TIME_GROUPS, in native code (the kernels: convolutions,
    backward, optimizer) and in the rest, from cProfile over `steps` steps after one warm-up step. Profiling
    adds a little to every Python call, so these Python figures are upper bounds."""
    torch.manual_seed(0)
    cfg, module = training_module(pipeline, seg, scale)
    loader = DataLoader(_Repeat(training_sample(cfg), batch_size * (steps + 1)), batch_size=batch_size)
    module.train()
    profiler = cProfile.Profile()

    class _Profile(L.Callback):  # the steps after the first, hooks included
        def on_train_batch_start(self, trainer, *args) -> None:
            if trainer.global_step >= 2:   # two optimizer steps per batch (generator, discriminator)
                profiler.enable()

        def on_train_batch_end(self, *args) -> None:
            profiler.disable()

    _trainer(steps + 1, [_Profile()]).fit(module, train_dataloaders=loader)
    stats = pstats.Stats(profiler).stats   # {(file, line, name): (calls, prim, tottime, cumtime, callers)}
    totals = {name: 0.0 for name, _ in TIME_GROUPS} | {"native (kernels)": 0.0, "other": 0.0}
    for (file, _, _), (_, _, own, _, _) in stats.items():
        group = next((name for name, keys in TIME_GROUPS if any(k in file for k in keys)), None)
        group = group or ("native (kernels)" if file == "~" else "other")
        totals[group] += own
    step_ms = {k: 1000 * v / steps for k, v in totals.items()}
    total = sum(step_ms.values())
    return {"pipeline": pipeline, "seg": seg, "scale": scale, "batch": batch_size, "steps": steps,
            "step_ms": step_ms, "total_ms": total, "lightning_share": step_ms["Lightning"] / total}

BACKBONES = tuple(choices("seg"))   # every backbone of conf/seg/


def backbones(segs: tuple[str, ...] = BACKBONES, warmup: int = 1, repeats: int = 3) -> list[dict]:
    """Each segmentation backbone at the PAPER scale: total and trainable parameters (M) and the CPU
    forward time of one image at the paper's HR size (384x384), batch 1, eval, no_grad, median of
    `repeats` after `warmup` calls. Random weights (timing does not depend on them). DFormer runs
    with its default depth_source (the RGB image stands in for depth)."""
    rows = []
    for seg_name in segs:
        torch.manual_seed(0)
        cfg = compose(["+pipeline=fjl", f"+seg={seg_name}", "scale=paper"])
        seg = instantiate_part(cfg.seg).eval()
        hr = int(cfg.scale.hr)
        x = torch.rand(1, 3, hr, hr, generator=torch.Generator().manual_seed(0))
        times = []
        with torch.no_grad():
            for i in range(warmup + repeats):
                t = time.perf_counter()
                seg(x)
                if i >= warmup:
                    times.append(time.perf_counter() - t)
        rows.append({"seg": seg_name, "hr": hr,
                     "params_m": sum(p.numel() for p in seg.parameters()) / 1e6,
                     "trainable_m": sum(p.numel() for p in seg.parameters() if p.requires_grad) / 1e6,
                     "forward_ms": 1000 * statistics.median(times)})
    return rows


# The SAM configurations the paper may have timed (it names none): variant x the encoder's internal size.
SAM_TIMINGS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("vit_b @384", ()),
    ("vit_b @384 sam_decoder", ("seg.head=sam_decoder",)),
    ("vit_l @384", ("scale.vit.variant=vit_l",)),
    ("vit_h @384", ("scale.vit.variant=vit_h",)),
    ("vit_b @1024", ("seg.img_size=1024",)),
)


def cpu_description() -> str:
    """The CPU model and the vector / matrix extensions that decide bf16 and int8 speed (Linux /proc/cpuinfo)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown CPU"
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    model = next((v.strip() for k, v in fields.items() if k.strip() == "model name"), platform.processor())
    flags = set(next((v for k, v in fields.items() if k.strip() == "flags"), "").split())
    wanted = ("avx2", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_int8")
    return f"{model} ({' '.join(f for f in wanted if f in flags) or 'no AVX2'})"


def sam_ratios(rounds: int = 3) -> list[dict]:
    """SAM configurations against DeepLabV3+ at the paper scale: parameters, GFLOP and the CPU forward time
    of one 384x384 image (batch 1, eval, no_grad, random weights), each the median of `rounds` calls after a
    warm-up. The models take turns in every round, so load from other processes falls on all of them alike
    and the time ratios stay comparable."""
    x = torch.rand(1, 3, 384, 384, generator=torch.Generator().manual_seed(0))
    models = {}
    for name, overrides in (("deeplab @384", ("+seg=deeplab",)),
                            *((n, ("+seg=sam", *o)) for n, o in SAM_TIMINGS)):
        torch.manual_seed(0)
        cfg = compose(["+pipeline=fjl", *overrides, "scale=paper", "weights.allow_random=true"])
        models[name] = instantiate_part(cfg.seg).eval()
    times: dict[str, list[float]] = {name: [] for name in models}
    with torch.no_grad():
        for name, model in models.items():
            model(x)   # warm-up
        for _ in range(rounds):
            for name, model in models.items():
                t = time.perf_counter()
                model(x)
                times[name].append(time.perf_counter() - t)
    base = statistics.median(times["deeplab @384"])
    base_flops = flops_per_image(models["deeplab @384"], x)
    rows = []
    for name, model in models.items():
        flops = flops_per_image(model, x)
        ms = statistics.median(times[name])
        rows.append({"seg": name, "params_m": sum(p.numel() for p in model.parameters()) / 1e6,
                     "trainable_m": sum(p.numel() for p in model.parameters() if p.requires_grad) / 1e6,
                     "gflop": flops / 1e9, "forward_ms": 1000 * ms, "time_ratio": ms / base,
                     "flop_ratio": flops / base_flops})
    return rows


def paper_sam_ratio() -> float:
    """The paper's Table 3 time of PP-384 SAM over PP-384 DeepLab (RTX 4060 laptop GPU)."""
    t = {n: get_entry(n).paper["table3"]["seconds_per_image"] for n in ("pp384-sam", "pp384-deep")}
    return t["pp384-sam"] / t["pp384-deep"]


DEPLOY_BACKENDS = (("eager", "fp32"), ("eager", "bf16"), ("torchscript", "fp32"), ("pt2", "fp32"), ("onnx", "fp32"),
                   ("onnx", "int8"))


def _frames(cfg, split: str, n: int) -> np.ndarray:
    """The first n (at most the split's size) uint8 ULR frames (n, h, w, 3) of the config's data split, as its
    degradation makes them."""
    dataset = instantiate(cfg.data).whole_split_dataloader(split).dataset
    return np.stack([(dataset[i]["lr"].clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
                     for i in range(min(n, len(dataset)))])


# The architectures `deploy=true` times with random weights: the paper's, and the native-16x16 Ours (not in the paper).
DEPLOY_ARCHS = {"paper-shaped": (), "native": ("sr=rrdb_native",)}


def random_model(scale: str, arch: str = "paper-shaped") -> tuple:
    """(config, FrameModel) of Ours with DeepLab at ``scale`` in the architecture ``arch``, random weights. The
    deployed network only, built from its config: no training module, whose feature extractor at quick and medium
    is the hr_seg stage's segmenter (afe=hr_seg), a stage this bench neither has nor needs."""
    torch.manual_seed(0)
    cfg = compose(["+pipeline=ours", "+seg=deeplab", f"scale={scale}", *DEPLOY_ARCHS[arch],
                   "pipeline.sr_from=init", "pipeline.seg_from=init", "weights.allow_random=true",
                   "data.splits.train=16", "data.splits.test=4"])
    sr, sr_in = build_sr_part(cfg)
    network = ULRModel(sr, instantiate_part(cfg.seg), sr_in, out_size=int(cfg.scale.hr)).eval()
    return cfg, FrameModel(network, int(cfg.degrade.lr_size), ("labels", "logits"))


def _model_name(run: dict, ckpt) -> str:
    """A trained model's row name: its zoo entry and the identity overrides the entry has not got
    ('ours-native (pipeline.max_epochs=8)'), else its pipeline (a stage: 'ours_teacher'), else the file's name."""
    if not run.get("zoo"):
        return run.get("pipeline") or Path(str(ckpt)).name
    own = set(get_entry(run["zoo"]).overrides)
    extra = [o for o in run.get("overrides") or [] if in_identity(o) and o not in own
             and override_key(o) != "zoo"]
    return run["zoo"] + (f" ({', '.join(extra)})" if extra else "")


def deploy(scale: str | None, repeats: int, warmup: int, threads: int, ckpt: str | None = None,
           arch: str = "paper-shaped", calibration: int = 8, agreement_frames: int = 8) -> list[dict]:
    """Every backend x precision of one model at batch 1: ms/frame (median of `repeats` after `warmup`, the
    backends taking turns), frames/s, GFLOP/frame, the ratio to eager fp32, and the label agreement with eager
    fp32. With `ckpt` (a trained model, at its own scale) the agreement, the mIoU and its change are on its test
    split; without, the agreement is on `agreement_frames` frames of the scale's synthetic test split (random
    weights: the precision's effect on the same network, no mIoU).

    Without `ckpt` the model is Ours with DeepLab at `scale` with random weights, in the architecture `arch` of
    DEPLOY_ARCHS: paper-shaped is the authors' (at the paper scale: 23-block RRDB on the 96x96 bicubic copy,
    DeepLabV3+ ResNet-101 at 384); native runs the generator on the 16x16 frame and segments its smaller output."""
    torch.set_num_threads(threads)
    if ckpt:
        loaded = load_checkpoint(ckpt)
        model, split = frame_model(loaded, ("labels", "logits")), load_split(loaded, "test")
        frames, truth = split.frames, split.labels
        calib = load_split(loaded, "train", limit=calibration).frames
        scale = loaded.run.get("scale") or scale
        name = _model_name(loaded.run, ckpt)
        arch = "native" if any(o.startswith("sr=rrdb_native") for o in loaded.run.get("overrides") or []) \
            else "paper-shaped"
    else:
        cfg, model = random_model(scale, arch)
        calib, name = _frames(cfg, "train", calibration), f"ours ({arch}, random weights)"
        frames, truth = _frames(cfg, "test", agreement_frames), None
    frame = calib[:1]
    runners = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend, precision in DEPLOY_BACKENDS:
            path = Path(tmp) / f"model-{precision}{FORMATS.get(backend, '')}"
            if backend == "eager":
                runners[backend, precision] = EagerRunner(model, torch.bfloat16 if precision == "bf16" else None)
            elif precision == "int8":
                runners[backend, precision] = load_runner(
                    quantize_int8(Path(tmp) / "model-fp32.onnx", path, calib), threads)
            else:
                runners[backend, precision] = load_runner(export_file(model, backend, path), threads)
        times: dict[tuple[str, str], list[float]] = {k: [] for k in runners}
        for runner in runners.values():
            for _ in range(warmup):
                runner(frame)
        for _ in range(repeats):
            for key, runner in runners.items():
                t = time.perf_counter()
                runner(frame)
                times[key].append(time.perf_counter() - t)
        gflop = flops_per_image(model, torch.from_numpy(frame)) / 1e9
        reference = run_batches(runners["eager", "fp32"], frames)
        base = statistics.median(times["eager", "fp32"])
        rows = []
        for (backend, precision), runner in runners.items():
            ms = 1000 * statistics.median(times[backend, precision])
            row = {"model": name, "ckpt": str(ckpt) if ckpt else None, "arch": arch, "scale": scale,
                   "backend": backend, "precision": precision, "threads": threads, "repeats": repeats,
                   "ms": ms, "fps": 1000 / ms, "gflop": gflop, "speedup": 1000 * base / ms}
            row |= compare(reference, run_batches(runner, frames), truth)
            rows.append(row)
    return rows


def write_deploy_results(out: str | os.PathLike, rows: list[dict], command: str) -> Path:
    """OUT/results.json with a ``deploy`` block (the report's deployment table and speed figure read it)."""
    block = {"cpu": cpu_description(), "cores": os.cpu_count(), "torch": torch.__version__, "command": command,
             "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows}
    return atomic_write_json(Path(out) / "results.json", {"deploy": block})


ARGS = KeyValueArgs(
    "ulrzoo bench",
    optional={"scales": ("quick,paper", "comma-separated scales"),
              "segs": ("deeplab,sam", "comma-separated backbones"),
              "pipeline": ("fjl", "the pipeline timed"),
              "steps": (None, "timed training steps (default: 10 quick, 2 paper; gpu: 5)"),
              "paper_batch": (2, "batch at paper scale (the paper trains at 16)"),
              "backbones": (False, "instead: each segmentation backbone at paper scale (params, CPU forward at 384x384)"),
              "sam_ratios": (False, "instead: SAM vit_b/l/h at 384 and vit_b at 1024 internally against DeepLab"),
              "rounds": (3, "timed calls per model with sam_ratios=true"),
              "deploy": (False, "instead: every backend x precision at batch 1 (ms/frame, frames/s, GFLOP, ratio to eager)"),
              "threads": (torch.get_num_threads(), "intra-op threads (deploy)"),
              "ckpt": ([], "deploy: a trained model, timed beside the random-weight ones, with its label agreement, "
                           "mIoU and mIoU change on its test split"),
              "archs": (",".join(DEPLOY_ARCHS), f"deploy: random-weight architectures at each of scales "
                                                f"({', '.join(DEPLOY_ARCHS)})"),
              "out": (None, "deploy: write OUT/results.json (ulrzoo report reads it); gpu: OUT/gpu.json"),
              "repeats": (None, "deploy: timed frames (default: 20 quick, 3 paper); gpu: per model and precision "
                                "(default 20)"),
              "where": (False, "instead: where a Lightning training step's time goes (cProfile, by package), per segs"),
              "gpu": (False, "instead: the GPU check (inference fp32/bf16, a training step, Table 3's GPU-hours, "
                             "the CUDA forward test)"),
              "device": ("cuda", "gpu: the device timed (cpu: the same code on the CPU, to check its structure)"),
              "scale": ("paper", "gpu: the scale of the models timed"),
              "warmup": (None, "gpu: untimed calls before each timing (default 3)"),
              "budget_s": (480, "gpu: seconds for the whole check; a part that would start later is skipped")},
    types={"steps": int, "paper_batch": int, "rounds": int, "threads": int, "repeats": int, "backbones": boolean,
           "sam_ratios": boolean, "deploy": boolean, "where": boolean, "gpu": boolean, "warmup": int,
           "budget_s": float},
    choices={"device": ("cuda", "cpu"), "scale": tuple(choices("scale"))},
    repeat=("ckpt",), overrides=False, doc=__doc__.split("\n", 2)[2],
    old_flags={"--scales": "scales", "--segs": "segs", "--pipeline": "pipeline", "--steps": "steps",
               "--paper-batch": "paper_batch", "--backbones": "backbones=true", "--sam-ratios": "sam_ratios=true",
               "--rounds": "rounds", "--deploy": "deploy=true", "--threads": "threads", "--ckpt": "ckpt",
               "--archs": "archs", "--out": "out", "--repeats": "repeats", "--where": "where=true",
               "--gpu": "gpu=true"})


def main(argv: list[str] | None = None) -> int:
    """CLI entry: `loader ...` is the data-loader bench (``ulrzoo.cli.loader_bench``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["loader"]:
        from ulrzoo.cli import loader_bench

        return loader_bench.main(argv[1:])
    return run_main(ARGS, lambda settings, _: _bench(SimpleNamespace(**settings), argv), argv,
                    errors=(ConfigError,), runtime=(CheckpointFormatError, FileNotFoundError, ValueError))


def check_settings(args) -> None:
    """Every setting before any model is built or timed: one ConfigError naming the key and what it takes."""
    for key, allowed in (("scales", tuple(choices("scale"))), ("segs", BACKBONES), ("archs", tuple(DEPLOY_ARCHS))):
        value = getattr(args, key)
        unknown = [v for v in value.split(",") if v not in allowed and v]
        if unknown:
            raise ConfigError(f"{key}={value}: unknown {', '.join(map(repr, unknown))}; give a comma-separated "
                              f"list from {', '.join(allowed)}")
    for key in ("threads", "steps", "repeats", "rounds", "paper_batch"):
        value = getattr(args, key)
        if value is not None and value < 1:
            raise ConfigError(f"{key}={value}: give a whole number of at least 1")
    if args.warmup is not None and args.warmup < 0:
        raise ConfigError(f"warmup={args.warmup}: give a whole number of at least 0")
    if args.budget_s < 0:
        raise ConfigError(f"budget_s={args.budget_s:g}: give a number of seconds of at least 0")
    if args.gpu and args.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda: no CUDA device is visible (torch.cuda.is_available() is false); run this on "
                          "a GPU machine, or give device=cpu to check the command's structure on this CPU")
    for ckpt in args.ckpt:
        if not Path(ckpt).exists():
            raise ConfigError(f"ckpt={ckpt}: no such run folder or model file (a run folder, its weights.pt, or a "
                              "converted authors' checkpoint)")
    if (args.deploy or args.gpu) and args.out:
        why = unwritable(args.out)
        if why:
            raise ConfigError(f"out={args.out}: cannot write there ({why}); choose another out= or make it writable")


def _command(argv: list[str]) -> str:
    """The command line as key=value arguments (old flags translated), for the results files."""
    return "ulrzoo bench " + shlex.join(translate_old_flags(argv, ARGS.old_flags, warn=False))


def _bench(args, argv: list[str]) -> int:
    check_settings(args)
    warnings.filterwarnings("ignore")
    if args.gpu:
        from ulrzoo.cli import bench_gpu  # imported here: it builds on this module's helpers

        return bench_gpu.run(args, _command(argv))
    if args.deploy:
        torch.set_num_threads(args.threads)
    print(f"ulrzoo bench · torch {torch.__version__} · {torch.get_num_threads()} threads · {os.cpu_count()} cores · "
          f"{cpu_description()}")
    if args.deploy:
        print(f"{'model':<34}{'scale':<8}{'backend':<13}{'precision':<11}{'threads':>8}{'ms/frame':>10}{'frames/s':>10}"
              f"{'GFLOP':>8}{'vs eager fp32':>15}{'labels = fp32':>15}{'mIoU':>8}{'mIoU change':>13}")
        jobs = [(None, scale, arch) for scale in filter(None, args.scales.split(","))
                for arch in filter(None, args.archs.split(","))] + [(ckpt, None, None) for ckpt in args.ckpt]
        rows = []
        for ckpt, scale, arch in jobs:
            quick = ckpt is not None or scale != "paper"
            for r in deploy(scale, args.repeats or (20 if quick else 3), 3 if quick else 1, args.threads, ckpt,
                            arch or "paper-shaped"):
                agree = f"{100 * r['label_agreement']:.2f}%" if "label_agreement" in r else "-"
                miou = f"{r['mIoU']:.4f}" if r.get("mIoU") is not None else "-"
                change = f"{r['mIoU_change_points']:+.2f} pt" if "mIoU_change_points" in r else "-"
                print(f"{r['model'][:33]:<34}{r['scale']:<8}{r['backend']:<13}{r['precision']:<11}{r['threads']:>8}"
                      f"{r['ms']:>10.1f}{r['fps']:>10.2f}{r['gflop']:>8.1f}{r['speedup']:>14.2f}x{agree:>15}"
                      f"{miou:>8}{change:>13}", flush=True)
                rows.append(r)
        for lead in lead_rows(rows):
            print(f"lead, {lead_text(lead)}")
        if args.out:
            print(f"results: {write_deploy_results(args.out, rows, _command(argv))}")
        return 0
    if args.sam_ratios:
        print(f"{'seg (paper scale, 384 input)':<28}{'params M':>10}{'trainable M':>13}{'GFLOP':>9}"
              f"{'forward ms':>12}{'time / DeepLab':>16}{'FLOP / DeepLab':>16}")
        for r in sam_ratios(args.rounds):
            print(f"{r['seg']:<28}{r['params_m']:>10.2f}{r['trainable_m']:>13.2f}{r['gflop']:>9.1f}"
                  f"{r['forward_ms']:>12.1f}{r['time_ratio']:>16.2f}{r['flop_ratio']:>16.2f}", flush=True)
        print(f"paper (Table 3, RTX 4060 laptop GPU): PP-384 SAM / PP-384 DeepLab = {paper_sam_ratio():.2f}")
        return 0
    if args.where:
        names = [name for name, _ in TIME_GROUPS] + ["native (kernels)", "other"]
        print(f"{'pipeline':<9}{'seg':<9}{'scale':<7}{'step ms':>9}" + "".join(f"{n:>18}" for n in names)
              + f"{'Lightning share':>17}")
        for scale in args.scales.split(","):
            for seg in args.segs.split(","):
                quick = scale != "paper"   # quick and medium: CPU-sized
                r = where_time_goes(args.pipeline, seg, scale, 8 if quick else args.paper_batch,
                                    args.steps or (8 if quick else 2))
                print(f"{r['pipeline']:<9}{r['seg']:<9}{r['scale']:<7}{r['total_ms']:>9.1f}"
                      + "".join(f"{r['step_ms'][n]:>18.1f}" for n in names) + f"{100 * r['lightning_share']:>16.2f}%",
                      flush=True)
        return 0
    if args.backbones:
        print(f"{'seg':<9}{'scale':<7}{'HR':>5}{'params M':>10}{'trainable M':>13}{'forward ms (b1, eval)':>23}")
        for r in backbones():
            print(f"{r['seg']:<9}{'paper':<7}{r['hr']:>5}{r['params_m']:>10.2f}{r['trainable_m']:>13.2f}"
                  f"{r['forward_ms']:>23.1f}", flush=True)
        return 0
    head = f"{'pipeline':<9}{'seg':<9}{'scale':<7}{'HR':>5}{'batch':>6}{'SR+seg M':>10}{'infer ms/img':>14}" \
           f"{'train img/s':>13}{'bare img/s':>12}{'overhead':>10}{'per round':>14}"
    print(head)
    for scale in args.scales.split(","):
        for seg in args.segs.split(","):
            quick = scale != "paper"   # quick and medium: CPU-sized
            r = measure(args.pipeline, seg, scale, batch_size=8 if quick else args.paper_batch,
                        steps=args.steps or (4 if quick else 2), warmup=2 if quick else 1, repeats=10 if quick else 3,
                        rounds=4 if quick else 1)
            print(f"{r['pipeline']:<9}{r['seg']:<9}{r['scale']:<7}{r['hr']:>5}{r['batch']:>6}{r['params_m']:>10.2f}"
                  f"{r['infer_ms']:>14.1f}{r['train_img_s']:>13.2f}{r['bare_img_s']:>12.2f}{r['overhead']:>10.3f}"
                  f"{'-'.join(f'{v:.2f}' for v in r['overhead_rounds']):>14}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
