"""Model cards in the Hugging Face format: ``README.md`` with YAML front matter (library_name, tags, datasets,
metrics, model-index) and the body a user needs before using a model.

- ``from_run(RUN)``: a finished run folder (results.json, config.yaml, weights.pt); its seed group is the runs
  beside it with the same identity; its privacy rows come from its results.json and the privacy evaluations given.
- ``from_report(DIR, NAME)``: one zoo entry of a committed report (``DIR/tables/*.csv``, mean ± std over seeds),
  for results whose run folders (and weights) are not kept.
- ``render(card)``: the text; ``write(card, folder)`` writes ``folder/README.md`` atomically.
"""

from __future__ import annotations

import csv
import json
import os
import shlex
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ulrzoo.core.io import atomic_write_text
from ulrzoo.zoo.registry import ZooEntry, match_run, run_identity

CARD_FILE = "README.md"
# The resolved config's key settings, in the card's order: (label, dotted key).
KEY_SETTINGS = (("pipeline", "pipeline.name"), ("segmenter", "seg.name"), ("SR network", "sr._target_"),
                ("feature extractor (AFE)", "afe._target_"), ("discriminator", "disc._target_"),
                ("alpha", "pipeline.alpha"), ("loss weights", "pipeline.weights"),
                ("trained parts", "pipeline.train"), ("scale", "scale.name"), ("HR size", "scale.hr"),
                ("input (ULR) size", "degrade.lr_size"), ("degradation", "degrade.method"),
                ("8-bit input", "degrade.quantize"), ("epochs", "scale.epochs"), ("learning rate", "scale.lr"),
                ("batch size", "scale.batch_size"), ("classes", "num_classes"), ("depth input", "data.depth"))
MAIN_METRICS = ("mIoU", "mAcc")


class CardError(ValueError):
    """A folder that is no finished run, or a report without the entry; the message names it."""


@dataclass
class Metric:
    name: str
    mean: float
    std: float | None
    n: int
    per_seed: dict[str, float] = field(default_factory=dict)


@dataclass
class Card:
    """What a card says; ``render`` turns it into the README text."""

    name: str
    entry: ZooEntry | None
    overrides: list[str]
    data: str
    scale: str
    splits: dict[str, Any]
    settings: dict[str, Any]
    metrics: list[Metric]
    seeds: list[str]
    runs: list[str]
    privacy: list[dict[str, Any]] = field(default_factory=list)
    weights: str | None = None
    notes: list[str] = field(default_factory=list)
    privacy_note: str = ""
    runs_note: str = ""


def _nested(tree: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return None
        tree = tree[part]
    return tree


def key_settings(config: dict | None) -> dict[str, Any]:
    """The settings of KEY_SETTINGS present in a resolved config (class paths shortened to the class name)."""
    out: dict[str, Any] = {}
    for label, key in KEY_SETTINGS:
        value = _nested(config, key)
        if value is None:
            continue
        out[label] = value.rsplit(".", 1)[-1] if key.endswith("_target_") else value
    return out


def _number(value: Any) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def _inline(value: Any) -> str:
    if isinstance(value, (dict, list)):
        return "`" + json.dumps(value, separators=(", ", ": ")) + "`"
    return f"`{value}`"


# ----------------------------------------------------------------------------------------------- sources
def _numbers(test: dict) -> dict[str, float]:
    return {k: float(v) for k, v in test.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def _load(folder: Path) -> tuple[dict, dict | None]:
    path = folder / "results.json"
    if not path.is_file():
        raise CardError(f"{folder}: no results.json (not a finished run: give a run folder ulrzoo train wrote)")
    try:
        results = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CardError(f"{path}: corrupt results.json ({err}); rerun that run with retrain=true") from err
    if not isinstance(results, dict) or not isinstance(results.get("run"), dict):
        raise CardError(f"{path}: no `run` block (a privacy, deploy or nav result?); give a training run's folder")
    config_path = folder / "config.yaml"
    config = yaml.safe_load(config_path.read_text()) if config_path.is_file() else None
    return results, config


def _seed_group(folder: Path, results: dict) -> list[tuple[Path, dict]]:
    """The finished runs beside ``folder`` (its own included) with its identity, scale and data, by seed."""
    run = results["run"]
    identity = run_identity(run.get("overrides") or [])
    tops = [folder.parent]
    if folder.parent.name.rsplit("-", 1)[-1].startswith("seed"):   # <scale>-seedN/<overrides> layout
        tops.append(folder.parent.parent)
    group: dict[Path, dict] = {folder.resolve(): results}
    for top in tops:
        for path in sorted(top.glob("*/results.json")) + sorted(top.glob("*/*/results.json")):
            if path.parent.resolve() in group:
                continue
            try:
                other = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
            o = other.get("run") if isinstance(other, dict) else None
            if (isinstance(o, dict) and "eval" not in other and run_identity(o.get("overrides") or []) == identity
                    and (o.get("scale"), o.get("data")) == (run.get("scale"), run.get("data"))):
                group[path.parent.resolve()] = other
    return sorted(group.items(), key=lambda kv: (str(kv[1]["run"].get("seed")), str(kv[0])))


def _privacy_rows_of_run(folder: Path, results: dict, privacy_dirs: list[Path]) -> list[dict]:
    rows = []
    block = results.get("privacy")
    if isinstance(block, dict) and isinstance(block.get("P_non"), (int, float)):
        rows.append({"evaluator": block.get("evaluator", "?"), "resolution": None, "P_non": block["P_non"],
                     "from": block.get("from", "results.json")})
    for top in privacy_dirs:
        for path in sorted(Path(top).rglob("results.json")):
            try:
                raw = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
            for row in ((raw.get("privacy") or {}).get("rows") or []) if isinstance(raw, dict) else []:
                model = row.get("model_dir") or row.get("model")
                if row.get("source") != "sr" or not model:
                    continue
                model_path = Path(model)
                if (model_path if model_path.is_dir() else model_path.parent).resolve() != folder.resolve():
                    continue
                for evaluator, by in sorted((row.get("p_non") or {}).items()):
                    value = ((by or {}).get("all") or {}).get("p_non")
                    if isinstance(value, (int, float)):
                        rows.append({"evaluator": evaluator, "resolution": row.get("resolution"), "P_non": value,
                                     "from": str(path.parent)})
    return rows


def from_run(folder: str | Path, privacy_dirs: Iterable[str | Path] = (), zoo: dict[str, ZooEntry] | None = None) -> Card:
    """The card of a finished run folder (and its seed group: the same run at other seeds beside it)."""
    folder = Path(folder)
    results, config = _load(folder)
    run = results["run"]
    from ulrzoo.zoo.registry import load_zoo

    zoo = load_zoo() if zoo is None else zoo
    entry = zoo.get(run.get("zoo") or "") or match_run(run.get("overrides") or [], zoo)
    group = _seed_group(folder, results)
    seeds = [str(r["run"].get("seed")) for _, r in group]
    values: dict[str, dict[str, float]] = {}
    for (_, r), seed in zip(group, seeds):
        for metric, value in _numbers(r.get("test") or {}).items():
            values.setdefault(metric, {})[seed] = value
        seconds = _nested(r, "efficiency.seconds_per_image")
        if isinstance(seconds, (int, float)):
            values.setdefault("seconds_per_image", {})[seed] = float(seconds)
    metrics = []
    for metric, per_seed in values.items():
        v = list(per_seed.values())
        mean = sum(v) / len(v)
        std = (sum((x - mean) ** 2 for x in v) / (len(v) - 1)) ** 0.5 if len(v) > 1 else None
        metrics.append(Metric(metric, mean, std, len(v), per_seed))
    weights = folder / "weights.pt"
    recorded = _nested(results, "checkpoints.weights")
    return Card(
        name=entry.name if entry else f"{run.get('pipeline')}-{run.get('seg')}", entry=entry,
        overrides=[str(o) for o in run.get("overrides") or []], data=str(run.get("data")), scale=str(run.get("scale")),
        splits=dict(_nested(config, "data.splits") or {}), settings=key_settings(config), metrics=metrics, seeds=seeds,
        runs=[str(p) for p, _ in group], privacy=_privacy_rows_of_run(folder, results, [Path(p) for p in privacy_dirs]),
        weights="weights.pt" if weights.is_file() else (str(recorded) if recorded else None))


def _csv_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def from_report(report_dir: str | Path, name: str, zoo: dict[str, ZooEntry],
                config_for: Callable[[ZooEntry, str], dict | None] | None = None,
                privacy_dir: str | Path | None = None) -> Card:
    """The card of zoo entry ``name`` from a committed report's tables (mean ± std over seeds; no weights).

    ``config_for(entry, scale)``: the entry's resolved config at the report's scale (its key settings);
    ``privacy_dir``: a report of privacy evaluations (its ``tables/table8.csv`` and ``table7.csv`` rows)."""
    report_dir = Path(report_dir)
    entry = zoo[name]
    metrics: dict[str, Metric] = {}
    runs: list[str] = []
    data = scale = ""
    for path in sorted((report_dir / "tables").glob("*.csv")):
        for row in _csv_rows(path):
            if row.get("entry") != name or not row.get("ours_mean") or path.stem in ("robustness", "claims"):
                continue
            if row["metric"] in ("lr", "alpha") or row["metric"] in metrics:
                continue   # inputs, not results; a metric two tables share once
            std = float(row["ours_std"]) if row.get("ours_std") else None
            metrics[row["metric"]] = Metric(row["metric"], float(row["ours_mean"]), std, int(row["n"]))
            runs = runs or [r for r in (row.get("runs") or "").split(";") if r]
            data, scale = row.get("data") or data, row.get("scale") or scale
    if not metrics:
        raise CardError(f"{report_dir}/tables: no results for zoo entry {name!r} (entries with runs there: "
                        f"{', '.join(sorted(report_entries(report_dir))) or 'none'})")
    seeds = [r.rsplit("seed", 1)[-1] for r in runs if "seed" in r]
    config = config_for(entry, scale) if config_for else None
    card = Card(name=name, entry=entry, overrides=list(entry.overrides), data=data, scale=scale,
                splits=dict(_nested(config, "data.splits") or {}), settings=key_settings(config),
                metrics=list(metrics.values()), seeds=seeds, runs=runs,
                notes=["The numbers are the committed report's (mean ± sample std over the seeds); the run folders "
                       "and their weights were not kept, so the per-seed values are not in this card: "
                       f"`ulrzoo zoo run {name} seed=N` remakes a run and `ulrzoo zoo card RUN` its card."])
    card.runs_note = "the run folders the report read (not kept)"
    if privacy_dir is not None:
        card.privacy = _privacy_rows_of_report(Path(privacy_dir), name, card.settings.get("input (ULR) size"))
        card.privacy_note = (f"These rows are those of the privacy report `{privacy_dir}`: its SR runs (`from`) "
                             "are one seed each, trained under the recipe its README names, not the runs above.")
    return card


def _privacy_rows_of_report(privacy_dir: Path, name: str, lr_size: Any) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    table8 = [r for r in _csv_rows(privacy_dir / "tables" / "table8.csv")
              if r.get("entry") == name and r.get("ours_mean") and r["metric"] != "lr"]
    for row in table8:
        rows.append({"evaluator": "Table 8 (" + ("P-non, offline readers" if row["metric"] == "P_non"
                                                else f"zero-shot {row['metric']} on the privacy set") + ")",
                     "resolution": lr_size, "P_non" if row["metric"] == "P_non" else row["metric"]:
                     float(row["ours_mean"]), "from": row.get("runs") or ""})
    if table8 and lr_size:
        for row in _csv_rows(privacy_dir / "tables" / "table7.csv"):
            if row.get("metric") == f"r{lr_size}" and row.get("ours_mean"):
                rows.append({"evaluator": f"Table 7: {row['label']}", "resolution": lr_size,
                             "P_non": float(row["ours_mean"]), "from": f"{row.get('data')}, n={row.get('n')}"})
    return rows


def report_entries(report_dir: str | Path) -> list[str]:
    """The zoo entries a committed report has results for (its tables' rows with numbers), in file order."""
    names: dict[str, None] = {}
    for path in sorted((Path(report_dir) / "tables").glob("*.csv")):
        if path.stem in ("robustness", "claims"):
            continue
        for row in _csv_rows(path):
            if row.get("entry") and row.get("ours_mean") and row.get("runs"):
                names[row["entry"]] = None
    return list(names)


# ------------------------------------------------------------------------------------------------ render
def _front_matter(card: Card) -> dict[str, Any]:
    label = card.entry.label if card.entry else card.name
    tags = ["ulrzoo", "semantic-segmentation", "privacy-preserving", "ultra-low-resolution", "super-resolution",
            f"pipeline-{card.settings.get('pipeline', '?')}", f"backbone-{card.settings.get('segmenter', '?')}",
            f"scale-{card.scale}"]
    results = [{"task": {"type": "image-segmentation", "name": "Semantic segmentation"},
                "dataset": {"type": card.data, "name": f"{card.data} (test split)", "split": "test"},
                "metrics": [{"type": m.name, "name": m.name, "value": round(m.mean, 6)} for m in card.metrics
                            if m.name in MAIN_METRICS]}]
    return {"library_name": "ulrzoo", "license": "apache-2.0", "pipeline_tag": "image-segmentation", "tags": tags,
            "datasets": [card.data], "metrics": [m for m in MAIN_METRICS if any(x.name == m for x in card.metrics)],
            "model-index": [{"name": f"ulrzoo {card.name} ({label})", "results": results}]}


def _split_order(name: str) -> tuple[int, str]:
    return ({"train": 0, "val": 1, "test": 2}.get(name, 3), name)


def render(card: Card) -> str:
    """The README.md text: front matter, then the sections."""
    entry, s = card.entry, card.settings
    lr = s.get("input (ULR) size", 16)
    label = entry.label if entry else card.name
    lines = ["---", yaml.safe_dump(_front_matter(card), sort_keys=False).rstrip(), "---", "",
             f"# {label}: ulrzoo `{card.name}` ({card.scale} scale, {card.data})", "",
             f"Semantic segmentation from a **{lr}x{lr} RGB** frame, trained with ulrzoo "
             f"(pipeline `{s.get('pipeline', '?')}`, segmenter `{s.get('segmenter', '?')}`).", ""]
    lines += ["## Zoo entry", ""]
    if entry:
        lines += [f"- name: `{entry.name}` ({entry.label}); tables: {', '.join(entry.tables)}",
                  f"- overrides: `{shlex.join(entry.overrides)}`",
                  f"- reproduce: `ulrzoo zoo run {entry.name}`" + (f" (seeds {', '.join(card.seeds)}: add `seed=N`)"
                                                                   if card.seeds else "")]
        for table, numbers in entry.paper.items():
            lines.append(f"- the paper's {table}: " + ", ".join(f"{k} {_number(v)}" for k, v in numbers.items()))
    else:
        lines += [f"- not a zoo entry; overrides: `{shlex.join(card.overrides)}`"]
    lines += ["", "## Settings (the resolved config's key values)", "", "| setting | value |", "|---|---|"]
    lines += [f"| {k} | {_inline(v)} |" for k, v in s.items()] or ["| (no config.yaml) | - |"]
    lines += ["", "## Data and split", "",
              f"- data: `{card.data}`" + (" (ulrzoo's synthetic indoor scenes: not a real data set)"
                                          if card.data == "synthetic" else ""),
              "- split sizes: " + (", ".join(f"{k} {card.splits[k]}" for k in sorted(card.splits, key=_split_order))
                                   or "as configured"),
              "- the metrics below are on the test split; the best checkpoint is chosen by validation mIoU", ""]
    lines += ["## Test metrics", ""]
    seeds = card.seeds if any(m.per_seed for m in card.metrics) else []
    lines += ["| metric | mean ± std | n |" + "".join(f" seed {x} |" for x in seeds),
              "|---|---:|---:|" + "---:|" * len(seeds)]
    for m in card.metrics:
        stat = _number(m.mean) + (f" ± {_number(m.std)}" if m.std is not None else "")
        lines.append(f"| {m.name} | {stat} | {m.n} |" + "".join(
            f" {_number(m.per_seed[x]) if x in m.per_seed else '-'} |" for x in seeds))
    if card.seeds and not seeds:
        lines += ["", f"Seeds: {', '.join(card.seeds)}."]
    lines += [*([""] + card.notes if card.notes else []), ""]
    hr = s.get("HR size", "HR")
    sees = (f"- Input: the full {hr}x{hr} RGB image: this is the HR reference (PP-384), NOT a privacy-preserving "
            "model; it sees everything the camera does." if s.get("pipeline") == "hr_seg" else
            f"- Input: one RGB frame of {lr}x{lr} pixels, 8-bit (a camera that cannot capture more; ulrzoo makes it "
            f"from an HR image by {s.get('degradation', 'bicubic')} downsampling), plus a depth frame of the same "
            "size for RGB-D models.")
    lines += ["## What the model sees, and what it must not be used for", "",
              sees + f" Output: a label map of {s.get('classes', 'the')} indoor classes at {hr}x{hr}.",
              "- Intended use: research on privacy-preserving scene understanding, e.g. a robot's semantic map "
              "from a camera too coarse to capture readable faces, cards or screens.",
              "- Must not be used to identify, track or profile people, to read private content from images, "
              "or for any surveillance; nor as the only safeguard of privacy (the low resolution limits what "
              "a frame holds; the privacy rows below are measured, not guaranteed), nor in safety-critical "
              "control without its own validation.",
              "- Trained and tested on " + (f"`{card.data}` at the `{card.scale}` scale: its numbers say nothing "
                                           "about real photographs or the paper's setting." if card.data ==
                                           "synthetic" or card.scale != "paper" else f"`{card.data}`."), ""]
    lines += ["## Privacy evaluation", ""]
    if card.privacy:
        lines += ["| evaluator | input px | value | from |", "|---|---:|---:|---|"]
        for row in card.privacy:
            key = next(k for k in row if k not in ("evaluator", "resolution", "from"))
            lines.append(f"| {row['evaluator']} | {row['resolution'] or '-'} | {key} {_number(row[key])} | "
                         f"`{row['from']}` |")
        lines += ["", "P-non: the share of private items no reader could read or detect in the model's SR "
                      "output (1.0: none leaked)." + (f" {card.privacy_note}" if card.privacy_note else "")]
    else:
        lines.append("No privacy evaluation names this run (`ulrzoo privacy ckpt=RUN` makes one).")
    where = card.weights or "RUN/weights.pt"
    lines += ["", "## How to load it", "", "```bash",
              f"ulrzoo predict ckpt={where} input=frames/ out=pred/      # label maps of images, a folder or a video",
              f"ulrzoo export ckpt={where} format=onnx out=model.onnx   # one graph from the uint8 frame",
              "```", "", "```python", "from ulrzoo.inference import load_checkpoint",
              f"loaded = load_checkpoint({where!r})   # a run folder or its weights.pt",
              "sr, logits = loaded.model(loaded.preprocess(frame))", "```", ""]
    if not card.weights:
        lines += ["The weights of this result were not kept: `ulrzoo zoo run "
                  f"{card.name}` trains them (then `RUN` is the run folder it prints).", ""]
    if card.runs:
        lines += ["## Runs", "", *([card.runs_note[0].upper() + card.runs_note[1:] + ":", ""] if card.runs_note
                                   else []), *(f"- `{r}`" for r in card.runs), ""]
    return "\n".join(lines)


def link_cards(readme: str | Path, cards: dict[str, Path]) -> int:
    """Link each entry's name in a zoo README's table (a row ``| `NAME` | ...``) to its card; returns the rows
    linked. Idempotent: a linked name is left as it is (rerun it after ``ulrzoo report ... zoo_readme=``)."""
    readme = Path(readme)
    lines = readme.read_text().splitlines(keepends=True)
    linked = 0
    for i, line in enumerate(lines):
        for name, path in cards.items():
            cell = f"| `{name}` |"
            if line.startswith(cell):
                target = os.path.relpath(path, readme.parent)
                lines[i] = f"| [`{name}`]({target}) |" + line[len(cell):]
                linked += 1
    atomic_write_text(readme, "".join(lines))
    return linked


def write(card: Card, folder: str | Path) -> Path:
    """``folder/README.md``, written atomically."""
    return atomic_write_text(Path(folder) / CARD_FILE, render(card))
