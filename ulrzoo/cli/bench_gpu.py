"""`ulrzoo bench gpu=true` (old: `python -m ulrzoo.bench --gpu`): the GPU check, in at most budget_s seconds.

On one device (device=cuda; device=cpu runs the same code on the CPU to check its structure), at one scale:
  - inference ms/frame of Ours (pipeline ours, seg deeplab, the authors' architecture) and of the native-16x16
    model (sr=rrdb_native), at fp32 and bf16 (autocast): batch 1, eval, median of `repeats` after `warmup`;
  - one training step of Ours (generator, segmenter, discriminator, feature extractor, every loss: ``bench.bare_step``
    on a prebuilt batch), median ms of `steps` after `warmup`, and the peak memory;
  - from that step time, the GPU-hours of training every run of Table 3 at this scale;
  - the CUDA forward test (tests/train/test_pipeline.py::test_cuda_forward_matches_cpu), in a subprocess.
Weights are random where the pretrained files are not here (timing does not depend on them); nothing downloads.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import math
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from ulrzoo.cli import bench
from ulrzoo.config.compose import project_file
from ulrzoo.config.plan import Plan, stage_key, stage_overrides
from ulrzoo.config.validation import compose
from ulrzoo.core.io import atomic_write_json
from ulrzoo.data.preparation import PAPER_SIZES
from ulrzoo.models.afe import RadioFeatures
from ulrzoo.weights.lookup import needed_weights
from ulrzoo.zoo.registry import entries_in, get_entry

PRECISIONS: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16}
# The models timed at inference: name -> the architecture of bench.DEPLOY_ARCHS.
MODELS = {"ours": "paper-shaped", "native": "native"}
NATIVE_NOTE = ("native is sr=rrdb_native, the architecture of the distilled native model: distillation changes only "
               "its training, so the same network is timed")
# SUN RGB-D's train split as `ulrzoo prepare sunrgbd` makes it by default (split=paper), the data of Table 3.
TRAIN_IMAGES = PAPER_SIZES["train"]
TABLE3_NOTE = ("every run is costed at Ours' measured step time: an upper-bound-ish estimate, since the stages "
               "(hr_seg, sr_pretrain) and the other methods train fewer parts per step")
CUDA_TEST = ("tests/train/test_pipeline.py", "cuda_forward")
DEFAULTS = {"repeats": 20, "steps": 5, "warmup": 3}


def device_name(device: str) -> str:
    """The GPU's name, or the CPU model with its vector / matrix extensions."""
    return torch.cuda.get_device_name() if device == "cuda" else bench.cpu_description()


def synchronize(device: str) -> None:
    """Wait for the queued kernels: a CUDA call returns before its work is done."""
    if device == "cuda":
        torch.cuda.synchronize()


def median_seconds(call: Callable[[], Any], device: str, warmup: int, repeats: int) -> float:
    """The median wall time of `repeats` calls after `warmup` untimed ones."""
    for _ in range(warmup):
        call()
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        call()
        synchronize(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def precision_context(device: str, dtype: torch.dtype | None):
    """bf16 autocast on the networks (bench deploy's eager bf16), or plain fp32."""
    return torch.autocast(device, dtype=dtype) if dtype is not None else contextlib.nullcontext()


def inference_ms(scale: str, arch: str, device: str, warmup: int, repeats: int) -> dict:
    """ms/frame of the random-weight Ours in `arch` (uint8 16x16 frame -> labels and logits), per precision."""
    _, model = bench.random_model(scale, arch)
    model = model.to(device)
    frame = torch.randint(0, 256, (1, *model.input_shape), dtype=torch.uint8, device=device)
    row: dict[str, Any] = {"arch": arch, "params_m": sum(p.numel() for p in model.parameters()) / 1e6}
    for precision, dtype in PRECISIONS.items():
        with torch.inference_mode(), precision_context(device, dtype):
            row[precision] = 1000 * median_seconds(lambda: model(frame), device, warmup, repeats)
    return row


def peak_memory_mb(device: str) -> tuple[float, str]:
    """(MB, what the figure is): CUDA's peak allocation since the last reset, or the process's peak RSS."""
    if device == "cuda":
        return torch.cuda.max_memory_allocated() / 2**20, "torch.cuda.max_memory_allocated over the timed steps"
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "peak RSS of the whole process (resource.getrusage), not of the step alone")


def _afe(cfg, module) -> dict:
    """What the feature extractor is and whether its pretrained files were missing. Random weights do not change
    the timing, except RADIO's: without its files a small random ViT stands in for RADIOv2.5-g."""
    inner = getattr(module.afe, "model", None)
    random = any(need.missing for need in needed_weights(cfg, ("afe",)))
    return {"afe": type(module.afe).__name__ + (f" ({type(inner).__name__})" if inner is not None else ""),
            "afe_params_m": sum(p.numel() for p in module.afe.parameters()) / 1e6, "afe_random": random,
            "afe_stand_in": random and isinstance(module.afe, RadioFeatures)}


def _afe_caveat(step: dict) -> str:
    if step["afe_stand_in"]:
        return " (a random stand-in: RADIOv2.5-g's files are not here, so this step is cheaper than the paper's)"
    return " (random weights)" if step["afe_random"] else ""


def training_step(scale: str, device: str, warmup: int, steps: int) -> dict:
    """ms per fp32 training step of Ours at `scale` and the batch of that scale, with its peak memory."""
    # Below the paper scale Ours' feature extractor is the hr_seg stage's segmenter, a stage this bench has not
    # got: the random resnet10t (afe=timm) stands in. The paper scale builds its own (RADIOv2.5-g).
    extra = ("weights.allow_random=true",) + (() if scale == "paper" else ("afe=timm",))
    cfg, module = bench.training_module("ours", "deeplab", scale, *extra)
    module.to(device).train()
    batch_size = int(cfg.scale.batch_size)
    batch = {k: v.to(device) if torch.is_tensor(v) else v
             for k, v in bench.stacked(bench.training_sample(cfg), batch_size).items()}
    opt_g, opt_d = module.configure_optimizers()
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    ms = 1000 * median_seconds(lambda: bench.bare_step(module, batch, opt_g, opt_d), device, warmup, steps)
    memory, memory_kind = peak_memory_mb(device)
    return {"ms": ms, "batch": batch_size, "hr": int(cfg.scale.hr), "precision": "fp32", "steps": steps,
            "warmup": warmup, "peak_memory_mb": memory, "peak_memory": memory_kind, **_afe(cfg, module)}


def steps_per_epoch(cfg, train_images: int = TRAIN_IMAGES) -> int:
    """Optimizer steps of one epoch: every batch (the last one partial), or the scale's limit_train_batches."""
    batches = math.ceil(train_images / int(cfg.scale.batch_size))
    limit = cfg.scale.limit_train_batches
    if limit is None:
        return batches
    return min(batches, int(limit)) if isinstance(limit, int) else int(batches * float(limit))


def _run_row(name: str, kind: str, cfg) -> dict:
    epochs, per_epoch = int(cfg.pipeline.max_epochs), steps_per_epoch(cfg)
    return {"run": name, "kind": kind, "epochs": epochs, "steps_per_epoch": per_epoch, "steps": epochs * per_epoch}


def table3_runs(scale: str) -> list[dict]:
    """Every training run of Table 3 at `scale`: each zoo entry of table3, then each stage those entries are
    trained from that no entry is, once (the stage cache trains a stage once for every run that shares it;
    the PP-384 entries are the hr_seg stages themselves)."""
    rows, entry_keys = [], set()
    stage_runs: dict[tuple[str, ...], str] = {}   # the stage's overrides -> its name
    for entry in entries_in("table3"):
        overrides = [*entry.overrides, f"scale={scale}"]
        cfg = compose(overrides)
        plan = Plan.from_config(cfg, overrides)
        if plan.is_stage:
            entry_keys.add(stage_key(cfg))
        rows.append(_run_row(entry.name, "entry", cfg))
        # Plan.stage_plans would compose every stage again for every entry: the entries share a few
        for stage in plan.stage_parts.values():
            stage_runs.setdefault(tuple(stage_overrides(overrides, stage)), stage)
    by_key: dict[str, dict] = {}
    for stage_run, stage in stage_runs.items():
        cfg = compose(list(stage_run))
        by_key.setdefault(stage_key(cfg), _run_row(f"{stage} stage", "stage", cfg))
    return rows + [row for key, row in by_key.items() if key not in entry_keys]


def table3_gpu_hours(scale: str, step_ms: float) -> dict:
    runs = table3_runs(scale)
    steps = sum(r["steps"] for r in runs)
    return {"gpu_hours": steps * step_ms / 3.6e6, "steps": steps, "step_ms": step_ms, "train_images": TRAIN_IMAGES,
            "note": TABLE3_NOTE, "runs": runs}


def _junit_outcome(report: Path) -> dict:
    """passed / failed / skipped counts of a pytest junit-xml report, and the first skip or failure message."""
    counts, detail = {"passed": 0, "failed": 0, "skipped": 0}, ""
    for case in ET.parse(report).iter("testcase"):
        outcome = next((child for child in case if child.tag in ("failure", "error", "skipped")), None)
        kind = "passed" if outcome is None else "skipped" if outcome.tag == "skipped" else "failed"
        counts[kind] += 1
        detail = detail or (outcome.get("message", "") if outcome is not None else "")
    status = "failed" if counts["failed"] else "passed" if counts["passed"] else "skipped" if counts["skipped"] \
        else "not collected"
    return {"status": status, **counts, "detail": detail}


def cuda_forward_test(timeout_s: float) -> dict:
    """The CUDA forward test run by pytest in a subprocess (a source checkout has the tests; a wheel has not)."""
    path, selection = CUDA_TEST
    test_file = project_file(path)
    if not test_file.exists():
        return {"status": "skipped", "detail": f"no {path} here (the tests are in a source checkout)"}
    gc.collect()   # the models timed before are garbage: give their GPU memory back to the test's process
    if torch.cuda.is_available():
        torch.cuda.empty_cache()
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.xml"
        # addopts cleared: the suite's own (-n 2 workers, -m 'not slow') are not this one test's
        command = [sys.executable, "-m", "pytest", "-q", "-o", "addopts=", "-p", "no:cacheprovider", str(test_file),
                   "-k", selection, f"--junitxml={report}"]
        try:
            done = subprocess.run(command, cwd=test_file.parents[2], capture_output=True, text=True,
                                  timeout=max(timeout_s, 1))
        except subprocess.TimeoutExpired:
            return {"status": "timed out", "detail": f"still running after {timeout_s:.0f} s (the budget left)"}
        if not report.exists():
            return {"status": "failed", "detail": f"pytest exited {done.returncode}: {done.stdout[-500:]}"}
        return _junit_outcome(report)


class Budget:
    """The check's seconds: a part that would start after `seconds` is recorded as skipped instead of run."""

    def __init__(self, seconds: float) -> None:
        self.seconds, self.start = seconds, time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def left(self) -> float:
        return self.seconds - self.elapsed()

    def run(self, part: str, work: Callable[[], dict]) -> dict:
        """work()'s figures and the seconds it took; {"skipped": why} past the budget; {"error": ...} for a torch
        error (CUDA out of memory, a kernel failure), so that the parts after it still run."""
        if self.left() <= 0:
            return {"skipped": f"budget_s={self.seconds:g} was spent ({self.elapsed():.0f} s) before {part} started"}
        start = time.perf_counter()
        try:
            figures = work()
        except RuntimeError as err:
            figures = {"error": f"{type(err).__name__}: {err}"}
        return figures | {"seconds": time.perf_counter() - start}


def measure_all(scale: str, device: str, counts: dict[str, int], budget: Budget) -> dict:
    """Every part of the check in order, each under the budget."""
    warmup, repeats, steps = counts["warmup"], counts["repeats"], counts["steps"]
    inference = {name: budget.run(f"inference of {name}",
                                  functools.partial(inference_ms, scale, arch, device, warmup, repeats))
                 for name, arch in MODELS.items()}
    step = budget.run("the training step", lambda: training_step(scale, device, warmup, steps))
    if "ms" in step:
        hours = budget.run("Table 3's GPU-hours", lambda: table3_gpu_hours(scale, step["ms"]))
    else:
        hours = {"skipped": "needs the training step's time, which was not measured"}
    test = budget.run("the CUDA forward test", lambda: cuda_forward_test(budget.left()))
    return {"inference": inference, "inference_note": NATIVE_NOTE, "repeats": repeats, "warmup": warmup,
            "train_step": step, "table3": hours, "cuda_forward_test": test}


def _why_not(part: dict) -> str:
    """The reason a part has no figures: its skip reason or its error."""
    return part.get("skipped") or part.get("error") or ""


def _outcome(part: dict) -> str:
    return "skipped" if "skipped" in part else "error"


def _figure(part: dict, key: str, fmt: str) -> str:
    return format(part[key], fmt) if key in part else _outcome(part)


def _print_inference(results: dict) -> None:
    print(f"{'model':<10}{'arch':<14}{'params M':>10}{'fp32 ms/frame':>15}{'bf16 ms/frame':>15}")
    for name, row in results["inference"].items():
        print(f"{name:<10}{MODELS[name]:<14}{_figure(row, 'params_m', '.2f'):>10}{_figure(row, 'fp32', '.2f'):>15}"
              f"{_figure(row, 'bf16', '.2f'):>15}")
        if _why_not(row):
            print(f"  {_why_not(row)}")
    print(f"({results['inference_note']}; batch 1, median of {results['repeats']} after {results['warmup']})")
    paper_s = get_entry("ours").paper["table3"]["seconds_per_image"]
    print(f"paper (Table 3, RTX 4060 laptop GPU): Ours {1000 * paper_s:.1f} ms/image")


def _print_training_step(step: dict) -> None:
    if "ms" not in step:
        print(f"training step of Ours: {_why_not(step)}")
        return
    print(f"training step of Ours (batch {step['batch']} at {step['hr']}, {step['precision']}): {step['ms']:.1f} ms; "
          f"peak memory {step['peak_memory_mb']:.0f} MB ({step['peak_memory']})")
    print(f"  feature extractor: {step['afe']}, {step['afe_params_m']:.1f} M parameters{_afe_caveat(step)}")


def _print_table3(hours: dict, scale: str) -> None:
    if "gpu_hours" not in hours:
        print(f"Table 3's GPU-hours: {_why_not(hours)}")
        return
    print(f"Table 3 at scale {scale} ({hours['train_images']} train images): {hours['steps']} steps x "
          f"{hours['step_ms']:.1f} ms = {hours['gpu_hours']:.2f} GPU-hours ({hours['note']})")
    print(f"  {'run':<20}{'kind':<7}{'epochs':>7}{'steps/epoch':>13}{'steps':>10}")
    for r in hours["runs"]:
        print(f"  {r['run']:<20}{r['kind']:<7}{r['epochs']:>7}{r['steps_per_epoch']:>13}{r['steps']:>10}")


def _print_cuda_test(test: dict) -> None:
    detail = test.get("detail") or _why_not(test)
    print(f"CUDA forward test: {test.get('status') or _outcome(test)}" + (f" ({detail})" if detail else ""))


def print_results(results: dict) -> None:
    print(f"ulrzoo bench gpu=true · {results['device']} · {results['device_name']} · torch {results['torch']} · "
          f"scale {results['scale']} · {results['elapsed_s']:.0f} of {results['budget_s']:g} s")
    _print_inference(results)
    _print_training_step(results["train_step"])
    _print_table3(results["table3"], results["scale"])
    _print_cuda_test(results["cuda_forward_test"])
    parts = {**{f"inference {name}": row for name, row in results["inference"].items()},
             "training step": results["train_step"], "Table 3": results["table3"],
             "CUDA test": results["cuda_forward_test"]}
    print("seconds per part: " + ", ".join(f"{name} {part['seconds']:.1f}" for name, part in parts.items()
                                           if "seconds" in part))


def run(args, command: str) -> int:
    """The check as `ulrzoo bench gpu=true ...` gives it (settings already checked); 1 if a part failed."""
    counts = {key: value if (value := getattr(args, key)) is not None else default for key, default in DEFAULTS.items()}
    budget = Budget(args.budget_s)
    results = {"device": args.device, "device_name": device_name(args.device), "torch": torch.__version__,
               "cuda": torch.version.cuda, "python": platform.python_version(), "scale": args.scale,
               "command": command, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               "budget_s": args.budget_s}
    results |= measure_all(args.scale, args.device, counts, budget)
    results["elapsed_s"] = budget.elapsed()
    print_results(results)
    if args.out:
        print(f"results: {atomic_write_json(Path(args.out) / 'gpu.json', results)}")
    parts = [*results["inference"].values(), results["train_step"], results["table3"], results["cuda_forward_test"]]
    failed = any("error" in p for p in parts) or results["cuda_forward_test"].get("status") in ("failed", "timed out")
    return 1 if failed else 0
