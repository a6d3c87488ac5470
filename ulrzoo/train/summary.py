"""The one-screen summary printed at the end of a run (its last line names results.json)."""

from __future__ import annotations

from pathlib import Path


def _f(x) -> str:
    return "  n/a " if x is None else f"{x:.4f}"


def format_summary(results: dict) -> str:
    run, test, prior = results["run"], results["test"], results.get("prior")
    head = f"ulrzoo · {run['pipeline']} × {run['seg']} · scale {run['scale']} · seed {run['seed']}"
    lines = [head, "-" * len(head)]
    if results.get("reused"):
        lines.append("finished earlier: nothing retrained (retrain=true runs it again)")
    if results.get("stages"):
        for part, st in results["stages"].items():
            when = "when it ran" if results.get("reused") else "now"
            how = f"trained {when} in {st['seconds']:.0f} s" if st["status"] == "trained" else "reused from the cache"
            lines.append(f"stage  {st['name']:<12} [{st['key']}] -> {part}: {how}")
    else:
        lines.append("stages: none")
    if "mIoU" in test:
        lines.append(f"test ({test['images']} images)   mIoU {_f(test['mIoU'])}   mAcc {_f(test['mAcc'])}"
                     f"   pixel acc {_f(test.get('pixel_acc'))}" + (f"   PSNR {test['psnr']:.2f} dB" if test.get("psnr") else ""))
    elif test.get("psnr") is not None:
        lines.append(f"test ({test['images']} images)   PSNR {test['psnr']:.2f} dB")
    if "ARI" in test:
        lines.append(f"regions             ARI {_f(test.get('ARI'))}   covering {_f(test.get('covering'))}   "
                     f"boundary F {_f(test.get('BF'))}")
    if test.get("ssim") is not None:
        lines.append(f"image ({test['scored_image']})   SSIM {_f(test['ssim'])}   MPICD {_f(test.get('MPICD'))}"
                     f"   LPIPS {_f(test.get('lpips'))}   FID {_f(test.get('fid'))}")
    if prior:
        lines.append(f"location prior      mIoU {_f(prior['mIoU'])}   mAcc {_f(prior['mAcc'])}   "
                     "(most frequent train class per pixel)")
    if test.get("per_class_iou"):
        lines.append("per-class IoU:")
        cells = [f"{n:>10} {_f(v)}" for n, v in zip(test["class_names"], test["per_class_iou"])]
        lines += ["  " + "  ".join(cells[i:i + 4]) for i in range(0, len(cells), 4)]
    eff = results.get("efficiency")
    if eff:
        lines.append(f"inference {1000 * eff['seconds_per_image']:.1f} ms/image on {eff['device']} (batch 1)   "
                     f"{eff['flops_per_image'] / 1e9:.2f} GFLOPs   {results['params']['total'] / 1e6:.2f} M params")
    w = results["wall_seconds"]
    lines.append(f"wall time: {w['total']:.0f} s (stages {w['stages']:.0f} s, fit {w['fit']:.0f} s, test {w['test']:.0f} s)")
    if results.get("qualitative"):
        lines.append(f"qualitative grid: {results['qualitative']}")
    lines.append(f"results: {Path(run['dir']) / 'results.json'}")
    return "\n".join(lines)
