"""The report's figures, each as PNG and PDF: qualitative grid (Table 4's methods), mIoU vs alpha (Table 11),
mIoU/mAcc vs input resolution and the privacy-segmentation trade-off with its Pareto front (both Table 8),
the privacy set examples (one image per category through every view of a privacy evaluation).

Drawn off-screen (matplotlib's Agg canvas, no pyplot state) and written atomically. A figure whose
inputs are absent is skipped with a line saying why, so a partial sweep still gets a report.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ulrzoo.core.io import atomic_write_bytes
from ulrzoo.data.classes import colorize
from ulrzoo.report.collect import PrivacyResult, Record, RunResult
from ulrzoo.report.tables import PAPER_HR
from ulrzoo.zoo.registry import ZooEntry, entries_in

NO_PRIVACY = "P-non column missing (privacy evaluation not run)"
SAMPLE_KEYS = ("names", "lr", "sr", "pred", "label")


@dataclass
class FigureOutcome:
    """What a figure builder did: the files written (empty when skipped) and a one-line message."""

    name: str
    paths: list[Path]
    message: str


def save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Write `stem`.png and `stem`.pdf atomically."""
    FigureCanvasAgg(fig)
    paths = []
    for ext in ("png", "pdf"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=120, bbox_inches="tight")
        paths.append(atomic_write_bytes(stem.with_suffix(f".{ext}"), buf.getvalue()))
    return paths


# --- qualitative grid ---------------------------------------------------------------------------------


def load_samples(path: Path) -> dict[str, np.ndarray]:
    """samples.npz as arrays, checked: names (K,), lr (K,3,h,w), optional sr (K,3,H,W) and pred (K,H,W), label (K,H,W)."""
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files if k in SAMPLE_KEYS}
    for key in ("names", "lr", "label"):
        if key not in arrays:
            raise ValueError(f"{path}: samples.npz lacks '{key}' (has {sorted(arrays)}); rerun the run's test")
    k = len(arrays["names"])
    expected = {"lr": 4, "sr": 4, "pred": 3, "label": 3}
    for key, ndim in expected.items():
        if key in arrays and (arrays[key].ndim != ndim or arrays[key].shape[0] != k):
            raise ValueError(f"{path}: '{key}' has shape {arrays[key].shape}; expected {ndim} dims with {k} items "
                             f"(one per name)")
    return arrays


def _panel(ax, image: np.ndarray | None, title: str | None, empty: str = "") -> None:
    ax.set_xticks([])
    ax.set_yticks([])
    if image is None:
        ax.text(0.5, 0.5, empty, ha="center", va="center", fontsize=7, transform=ax.transAxes)
        ax.set_facecolor("#eeeeee")
    else:
        ax.imshow(image, interpolation="nearest")
    if title:
        ax.set_title(title, fontsize=7)


def _hwc(chw: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.transpose(chw, (1, 2, 0)))


def qualitative_figure(records: list[Record], stem: Path, max_rows: int = 4, max_methods: int = 6) -> FigureOutcome:
    """Rows = test images common to the methods; columns: LR input, SR and prediction per method, GT.

    Methods: the paper's qualitative set first (Table 4's best of each family), then the other runs in order.
    """
    chosen: list[tuple[Record, dict]] = []
    skipped = []
    featured = sorted(records, key=lambda r: r.entry is None or "table4" not in r.entry.tables)  # stable
    for record in featured:
        if record.kind != "run" or len(chosen) >= max_methods:
            continue
        run: RunResult | None = next((r for r in record.runs if r.samples), None)
        if run is None:
            continue
        try:
            chosen.append((record, load_samples(run.samples)))
        except (ValueError, OSError) as err:  # one bad file must not cost the whole report
            skipped.append(f"{run.samples}: {err}")
    if not chosen:
        return FigureOutcome("qualitative", [], "qualitative grid skipped: no run folder has samples.npz"
                             + (f" that reads ({'; '.join(skipped)})" if skipped else ""))
    common = [str(n) for n in chosen[0][1]["names"]]
    for _, s in chosen[1:]:
        names = {str(n) for n in s["names"]}
        common = [n for n in common if n in names]
    if not common:
        return FigureOutcome("qualitative", [], "qualitative grid skipped: the runs share no test image name")
    common = common[:max_rows]
    cols = 2 + 2 * len(chosen)
    fig = Figure(figsize=(1.3 * cols, 1.4 * len(common) + 0.4))
    axes = fig.subplots(len(common), cols, squeeze=False)
    first = chosen[0][1]
    for i, name in enumerate(common):
        j0 = list(map(str, first["names"])).index(name)
        _panel(axes[i, 0], _hwc(first["lr"][j0]), "LR input" if i == 0 else None)
        axes[i, 0].set_ylabel(name, fontsize=6)
        for m, (record, s) in enumerate(chosen):
            j = list(map(str, s["names"])).index(name)
            sr = _hwc(s["sr"][j]) if "sr" in s else None
            pred = colorize(s["pred"][j]) if "pred" in s else None
            _panel(axes[i, 1 + 2 * m], sr, f"{record.label}\nSR" if i == 0 else None, "HR input")
            _panel(axes[i, 2 + 2 * m], pred, f"{record.label}\nprediction" if i == 0 else None, "no segmenter")
        _panel(axes[i, -1], colorize(first["label"][j0]), "GT" if i == 0 else None)
    fig.tight_layout()
    note = f" (skipped unreadable: {'; '.join(skipped)})" if skipped else ""
    return FigureOutcome("qualitative", save_figure(fig, stem),
                         f"qualitative grid: {len(common)} images × {len(chosen)} methods{note}")


# --- curves against the paper -------------------------------------------------------------------------


def _ours_points(records: list[Record], entries: list[ZooEntry], x_key: str, y_key: str) -> list[tuple]:
    """(x, y mean, y std, label) for our records of these entries that have both values."""
    names = {e.name for e in entries}
    out = []
    for record in records:
        if record.kind == "run" and record.name in names:
            x, y = record.stat(x_key), record.stat(y_key)
            if x is not None and y is not None:
                out.append((x.mean, y.mean, y.std or 0.0, record.label))
    return sorted(out)


def _paper_points(table: str, entries: list[ZooEntry], x_key: str, y_key: str, x_default=None) -> list[tuple]:
    out = []
    for entry in entries:
        paper = entry.paper.get(table, {})
        x = paper.get(x_key, x_default)
        if x is not None and paper.get(y_key) is not None:
            out.append((x, paper[y_key], entry.label))
    return sorted(out)


def alpha_figure(records: list[Record], zoo: dict[str, ZooEntry], stem: Path) -> FigureOutcome:
    """mIoU against alpha (the paper's Table 11): the paper's curve, and ours (mean ± std over seeds) where alpha
    runs exist."""
    entries = entries_in("table11", zoo)
    paper = _paper_points("table11", entries, "alpha", "mIoU")
    ours = _ours_points(records, entries, "alpha", "mIoU")
    if not paper and not ours:
        return FigureOutcome("alpha", [], "mIoU vs alpha (Table 11) skipped: no table11 entries in the zoo and no runs")
    fig = Figure(figsize=(4.5, 3.2))
    ax = fig.subplots()
    if paper:
        ax.plot([p[0] for p in paper], [p[1] for p in paper], "o--", color="gray", label="paper")
    if ours:
        ax.errorbar([p[0] for p in ours], [p[1] for p in ours], yerr=[p[2] for p in ours], fmt="s-",
                    color="C0", capsize=3, label="ulrzoo")
    ax.set_xlabel("alpha (CE weight)")
    ax.set_ylabel("mIoU")
    ax.set_title("mIoU vs alpha (paper Table 11)" + ("" if ours else " (no ulrzoo alpha runs yet)"), fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return FigureOutcome("alpha", save_figure(fig, stem),
                         f"mIoU vs alpha (Table 11): {len(paper)} paper points, {len(ours)} of ours")


def resolution_figure(records: list[Record], zoo: dict[str, ZooEntry], stem: Path) -> FigureOutcome:
    """mIoU and mAcc against the input side (the paper's Table 8; HR input drawn at its own side), the paper's and
    ours."""
    entries = entries_in("table8", zoo)
    fig = Figure(figsize=(7.5, 3.2))
    axes = fig.subplots(1, 2)
    counts = []
    for ax, metric in zip(axes, ("mIoU", "mAcc")):
        paper = _paper_points("table8", [e for e in entries if e.pipeline != "hr_seg"], "lr", metric)
        paper_hr = _paper_points("table8", [e for e in entries if e.pipeline == "hr_seg"], "lr", metric, PAPER_HR)
        ours = _ours_points(records, entries, "lr", metric)
        counts.append(len(paper) + len(paper_hr) + len(ours))
        if paper:
            ax.plot([p[0] for p in paper], [p[1] for p in paper], "o--", color="gray", label="paper (Ours-N)")
        for x, y, label in paper_hr:
            ax.plot([x], [y], "^", color="gray", label=f"paper {label}")
        if ours:
            ax.errorbar([p[0] for p in ours], [p[1] for p in ours], yerr=[p[2] for p in ours], fmt="s",
                        color="C0", capsize=3, label="ulrzoo")
        ax.set_xscale("log", base=2)
        ax.set_xlabel("input side (px)")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if not any(counts):
        return FigureOutcome("resolution", [], "mIoU/mAcc vs resolution (Table 8) skipped: no table8 entries or runs")
    n_ours = len(_ours_points(records, entries, "lr", "mIoU"))
    fig.suptitle("Segmentation vs input resolution (paper Table 8)"
                 + ("" if n_ours else " (no ulrzoo resolution runs yet)"), fontsize=9)
    fig.tight_layout()
    return FigureOutcome("resolution", save_figure(fig, stem),
                         f"mIoU/mAcc vs resolution (Table 8): {n_ours} points of ours")


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both axes (both maximized), sorted by x."""
    front = []
    for i, (x, y) in enumerate(points):
        dominated = any(qx >= x and qy >= y and (qx > x or qy > y) for j, (qx, qy) in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i])


def privacy_figure(records: list[Record], zoo: dict[str, ZooEntry], stem: Path) -> FigureOutcome:
    """x = P-non (share of frames whose content cannot be read), y = mIoU zero-shot on the same privacy set; the
    paper's points (Table 8), ours, Pareto front."""
    paper = _paper_points("table8", entries_in("table8", zoo), "P_non", "mIoU")
    ours = []
    for record in records:
        p, y = record.stat("P_non"), record.stat("privacy_mIoU")
        if p is not None and y is not None:
            ours.append((p.mean, y.mean, record.label))
    if not paper and not ours:
        return FigureOutcome("privacy", [], "privacy trade-off (Table 8) skipped: no P-non values (paper or ours)")
    fig = Figure(figsize=(4.8, 3.6))
    ax = fig.subplots()
    points = [(p[0], p[1]) for p in paper + ours]
    front = pareto_front(points)
    ax.plot([points[i][0] for i in front], [points[i][1] for i in front], "-", color="C3", alpha=0.6,
            label="Pareto front")
    ax.scatter([p[0] for p in paper], [p[1] for p in paper], marker="o", color="gray", label="paper")
    if ours:
        ax.scatter([p[0] for p in ours], [p[1] for p in ours], marker="s", color="C0", label="ulrzoo")
    for x, y, label in paper + ours:
        ax.annotate(label, (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("P-non (privacy: share of unreadable frames)")
    ax.set_ylabel("mIoU (zero-shot on the privacy set)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    message = f"privacy trade-off (Table 8): {len(paper)} paper points, {len(ours)} of ours"
    if not ours:
        ax.set_title(f"Privacy vs segmentation (paper Table 8)\n{NO_PRIVACY}", fontsize=8, color="C3")
        message += f"; {NO_PRIVACY}"
    else:
        ax.set_title("Privacy vs segmentation (paper Table 8)", fontsize=9)
    return FigureOutcome("privacy", save_figure(fig, stem), message)


def privacy_examples_figure(privacy: list[PrivacyResult], stem: Path) -> FigureOutcome:
    """One image per category (rows) at full size, raw at each resolution and through each SR / attack model
    (columns), from the examples files of the evaluations of one set. Written only into the report folder."""
    examples: dict[str, np.ndarray] = {}
    first_set = privacy[0].label if privacy else None
    for res in privacy:  # every evaluation of the first one's set: raw views and model outputs may be apart
        path = res.folder / str(res.block.get("examples") or "")
        if res.label == first_set and path.is_file():
            with np.load(path) as z:
                examples.update({k: z[k] for k in z.files if k not in examples})
    if not examples:
        return FigureOutcome("privacy_examples", [], "privacy examples skipped: no privacy evaluation with "
                                                    "privacy_examples.npz among the inputs")
    cats = list(dict.fromkeys(k.split("/")[0] for k in examples))
    cols = list(dict.fromkeys(k.split("/", 1)[1] for k in examples))
    fig = Figure(figsize=(1.3 * len(cols), 1.4 * len(cats) + 0.5))
    axes = np.atleast_2d(fig.subplots(len(cats), len(cols), squeeze=False))
    for i, cat in enumerate(cats):
        for j, col in enumerate(cols):
            _panel(axes[i, j], examples.get(f"{cat}/{col}"), col if i == 0 else None)
            if j == 0:
                axes[i, j].set_ylabel(cat, fontsize=7)
    fig.suptitle("Privacy set examples: full image, raw views at each resolution (shown upsampled) and model "
                 "outputs, downsized to 96 px", fontsize=7)
    fig.tight_layout()
    return FigureOutcome("privacy_examples", save_figure(fig, stem),
                         f"privacy examples: {len(cats)} categories x {len(cols)} views")


BENCH_MARKERS = {"eager": "o", "torchscript": "v", "pt2": "^", "onnx": "D"}


def speed_figure(records: list[Record], results: list[dict], stem: Path) -> FigureOutcome:
    """Test mIoU against ms/frame (log scale): each zoo record's own eager fp32 time (taken when it was tested)
    and each trained-model row of the deployment bench (``ulrzoo bench deploy=true out=``)."""
    runs = []
    for record in records:
        seconds, miou = record.stat("seconds_per_image"), record.stat("mIoU")
        if record.kind == "run" and seconds is not None and miou is not None:
            runs.append((1000 * seconds.mean, miou.mean, f"{record.label} [{record.scale}/{record.data}]"))
    bench = [(r["ms"], r["mIoU"], r) for res in results for r in res["deploy"]["rows"] if r.get("mIoU") is not None]
    if not runs and not bench:
        return FigureOutcome("speed", [], "speed figure skipped: no run with mIoU and s/image, no trained bench row")
    fig = Figure(figsize=(6.0, 4.2))
    ax = fig.subplots()
    if runs:
        ax.scatter([p[0] for p in runs], [p[1] for p in runs], marker="s", color="gray",
                   label="runs (eager fp32, timed at test)")
        for x, y, label in runs:
            ax.annotate(label, (x, y), fontsize=5, xytext=(3, 2), textcoords="offset points", color="gray")
    def model_of(r: dict) -> str:
        return f"{r['model']} [{r['scale']}]"

    models = list(dict.fromkeys(model_of(r) for _, _, r in bench))
    for i, model in enumerate(models):   # a colour per trained model, a marker per backend (legend only)
        ax.scatter([], [], color=f"C{i}", marker="s", label=f"bench: {model}")
    for backend, marker in BENCH_MARKERS.items():
        ax.scatter([], [], color="black", marker=marker, facecolors="none", label=backend)
    for x, y, r in bench:
        ax.scatter([x], [y], color=f"C{models.index(model_of(r))}", marker=BENCH_MARKERS.get(r["backend"], "o"))
        if r["precision"] != "fp32":
            ax.annotate(r["precision"], (x, y), fontsize=5, xytext=(3, -6), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("ms per frame (batch 1, CPU; log scale)")
    ax.set_ylabel("test mIoU")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, loc="best")
    ax.set_title("Segmentation quality against speed (times from different runs are not comparable)", fontsize=8)
    return FigureOutcome("speed", save_figure(fig, stem), f"speed figure: {len(runs)} runs, {len(bench)} bench rows")


def make_figures(records: list[Record], zoo: dict[str, ZooEntry], out_dir: Path,
                 privacy: list[PrivacyResult] = (), deploy: list[dict] = ()) -> list[FigureOutcome]:
    """Every figure into `out_dir` (PNG + PDF each)."""
    out_dir = Path(out_dir)
    figures = [
        qualitative_figure(records, out_dir / "qualitative"),
        alpha_figure(records, zoo, out_dir / "alpha"),
        resolution_figure(records, zoo, out_dir / "resolution"),
        privacy_figure(records, zoo, out_dir / "privacy"),
        speed_figure(records, list(deploy), out_dir / "speed"),
    ]
    if privacy:  # only with a privacy evaluation among the report's inputs
        figures.append(privacy_examples_figure(list(privacy), out_dir / "privacy_examples"))
    return figures
