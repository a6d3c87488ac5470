"""Find finished runs under the folders given, load their results, and group them into records.

A run folder is finished when it holds `results.json` (written last by `ulrzoo.train.run`). An eval folder
(`ulrzoo eval`) holds one too, with an extra `eval` key; its `run` key is the checkpoint's
training run. A record is one zoo entry (or one unmatched method) at one data set and scale: the
seeds of that method, summarized as mean ± sample std.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from ulrzoo.zoo.registry import ZooEntry, load_zoo, match_run, run_identity

RESULTS_FILE = "results.json"
CONFIG_FILE = "config.yaml"
SAMPLES_FILE = "samples.npz"
# Folders inside a run that never hold another run: not walked (they can be large).
_NOT_RUNS = frozenset({"checkpoints", "logs", "wandb", "lightning_logs", ".hydra", "__pycache__"})


# Table 8's P-non of a run, in order of preference: the paper's readability-aware VLM, else the offline readers.
TABLE8_PREFERENCE = ("vlm/readability", "offline")


class ReportInputError(ValueError):
    """A results.json (or a folder given to the report) that cannot be used; the message names the file."""


@dataclass(frozen=True)
class Stat:
    """One metric over the seeds of a record: mean, sample std (None for a single run) and count; ``ci95`` is a
    95% interval (low, high) where the source gives one (a P-non's Wilson interval over its images)."""

    mean: float
    std: float | None
    n: int
    ci95: tuple[float, float] | None = None

    @classmethod
    def of(cls, values: list[float]) -> Stat | None:
        values = [float(v) for v in values if v is not None and math.isfinite(float(v))]
        if not values:
            return None
        std = float(np.std(values, ddof=1)) if len(values) > 1 else None
        return cls(mean=float(np.mean(values)), std=std, n=len(values))


def display_path(path: str | os.PathLike) -> str:
    """A folder relative to the current folder when it lies below it, so committed tables name no machine's paths."""
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive on Windows
        return str(path)
    return str(path) if rel.startswith("..") else rel


def _nested(tree: dict | None, dotted: str):
    """tree['a']['b'] for 'a.b'; None when any level is absent."""
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


@dataclass(frozen=True)
class RunResult:
    """One finished run (or evaluation): its folder, results.json and resolved config.yaml (None if absent)."""

    folder: Path
    results: dict
    config: dict | None

    @property
    def kind(self) -> str:
        """'run' for a training/test run; 'eval' for a zero-shot evaluation folder (another data set than the
        model's); 'in_domain' for an evaluation on the model's own data set (e.g. a larger test split: not
        zero-shot, so not Table 6's); 'robust' for an evaluation whose test frames another degradation made
        (`ulrzoo eval ... degrade_test=NAME`)."""
        block = self.results.get("eval")
        if not isinstance(block, dict):
            return "run"
        if self.degrade_test:
            return "robust"
        return "in_domain" if block.get("data") == self.run.get("data") else "eval"

    @property
    def degrade_test(self) -> str | None:
        """The conf/degrade name that made an evaluation's test frames in place of the model's own (else None)."""
        block = self.results.get("eval")
        return (block.get("degrade_test") or None) if isinstance(block, dict) else None

    @property
    def run(self) -> dict:
        return self.results["run"]

    @property
    def test(self) -> dict:
        return self.results.get("test") or {}

    @property
    def data(self) -> str | None:
        """The data set the test numbers are on: eval.data for an evaluation, run.data otherwise."""
        return self.results["eval"].get("data") if self.kind != "run" else self.run.get("data")

    @property
    def scale(self) -> str | None:
        return self.run.get("scale")

    @property
    def seed(self) -> int | None:
        return self.run.get("seed")

    @property
    def hr_input(self) -> bool:
        """The pipeline feeds the HR image to the segmenter (no ULR input): PP-384."""
        return _nested(self.config, "pipeline.sr_from") == "identity" or self.run.get("pipeline") == "hr_seg"

    def value(self, metric: str) -> float | None:
        """A number of this run by name: a `test` metric, seconds_per_image, P_non, privacy_mIoU / privacy_mAcc
        (zero-shot on the privacy set that gave the P-non), alpha or lr (input side)."""
        if metric == "seconds_per_image":
            return _nested(self.results, "efficiency.seconds_per_image")
        if metric == "P_non":
            return privacy_score(self.results.get("privacy"))
        if metric.startswith("privacy_"):
            privacy = self.results.get("privacy")
            value = _nested(privacy, f"segmentation.{metric[len('privacy_'):]}") if isinstance(privacy, dict) else None
            return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
        if metric == "alpha":
            return _nested(self.config, "pipeline.alpha")
        if metric == "lr":
            return _nested(self.config, "scale.hr" if self.hr_input else "degrade.lr_size")
        value = self.test.get(metric)
        return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None

    def missing_reason(self, metric: str) -> str | None:
        """Why a metric is null in results.json, when the run says so (e.g. LPIPS without local weights)."""
        notes = self.test.get("image_metric_notes") or {}
        return notes.get(metric)

    @property
    def samples(self) -> Path | None:
        path = self.folder / SAMPLES_FILE
        return path if path.is_file() else None


def privacy_score(privacy) -> float | None:
    """P-non from a run's `privacy` result: a number, or a dict with a `P_non` (or `p_non`) number."""
    if isinstance(privacy, (int, float)) and not isinstance(privacy, bool):
        return float(privacy)
    if isinstance(privacy, dict):
        for key in ("P_non", "p_non", "P-non"):
            if isinstance(privacy.get(key), (int, float)):
                return float(privacy[key])
    return None


def find_results(dirs: list[str | os.PathLike]) -> tuple[list[Path], list[Path]]:
    """results.json files under `dirs` (any depth), and the run folders without one (unfinished or failed).

    A folder counts as an unfinished run when it holds config.yaml but no results.json; a folder given on
    the command line that holds no results.json anywhere below it is reported the same way.
    """
    found: list[Path] = []
    unfinished: list[Path] = []
    for top in map(Path, dirs):
        if not top.is_dir():
            raise ReportInputError(f"{top}: not a folder; give run, sweep or eval folders (they hold results.json)")
        before = len(found)
        for root, subdirs, files in os.walk(top):
            subdirs[:] = sorted(d for d in subdirs if d not in _NOT_RUNS)
            if RESULTS_FILE in files:
                found.append(Path(root) / RESULTS_FILE)
            elif CONFIG_FILE in files:
                unfinished.append(Path(root))
        if len(found) == before and top not in unfinished:
            unfinished.append(top)
    unique = list(dict.fromkeys(p.resolve() for p in found))  # the same run given twice counts once
    return unique, unfinished


def load_run(results_path: Path) -> RunResult:
    """Read one results.json (and the config.yaml beside it); a clear error naming the file when corrupt."""
    results_path = Path(results_path)
    try:
        results = json.loads(results_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ReportInputError(f"{results_path}: corrupt results.json ({err}). Rerun that run with retrain=true, "
                               f"or move its folder out of the report's input.") from err
    missing = [k for k in ("run", "test") if not isinstance(results, dict) or not isinstance(results.get(k), dict)]
    if missing:
        raise ReportInputError(f"{results_path}: results.json lacks {missing} (not written by ulrzoo.train.run / "
                               f"ulrzoo.train.evaluate?); rerun that run with retrain=true or remove the file")
    for key in ("pipeline", "seg"):
        if key not in results["run"]:
            raise ReportInputError(f"{results_path}: run.{key} is missing; rerun that run with retrain=true")
    config = None
    config_path = results_path.parent / CONFIG_FILE
    if config_path.is_file():
        try:
            config = yaml.safe_load(config_path.read_text())
        except yaml.YAMLError as err:
            raise ReportInputError(f"{config_path}: unreadable config.yaml ({err}); rerun that run") from err
    return RunResult(folder=results_path.parent, results=results, config=config)


@dataclass
class Record:
    """The runs of one method (zoo entry, or an unmatched pipeline × seg × overrides) at one data set and scale."""

    entry: ZooEntry | None
    kind: str
    data: str | None
    scale: str | None
    runs: list[RunResult] = field(default_factory=list)
    degrade_test: str | None = None   # kind 'robust': the degradation that made the test frames

    @property
    def pipeline(self) -> str:
        return self.runs[0].run["pipeline"]

    @property
    def seg(self) -> str:
        return self.runs[0].run["seg"]

    @property
    def label(self) -> str:
        if self.entry is not None:
            return self.entry.label
        extra = sorted(o for o in run_identity(self.runs[0].run.get("overrides") or [])
                       if o.split("=")[0] not in ("pipeline", "seg"))
        return f"{self.pipeline} × {self.seg}" + (f" ({', '.join(extra)})" if extra else "")

    @property
    def name(self) -> str | None:
        return None if self.entry is None else self.entry.name

    @property
    def seeds(self) -> list:
        return [r.seed for r in self.runs]

    def stat(self, metric: str) -> Stat | None:
        stat = Stat.of([r.value(metric) for r in self.runs])
        if metric == "P_non" and stat is not None and len(self.runs) == 1:   # one evaluation: its Wilson interval
            privacy = self.runs[0].results.get("privacy")
            ci = privacy.get("ci95") if isinstance(privacy, dict) else None
            if isinstance(ci, (list, tuple)) and len(ci) == 2:
                stat = replace(stat, ci95=(float(ci[0]), float(ci[1])))
        return stat

    def missing_reasons(self, metric: str) -> list[str]:
        return sorted({m for r in self.runs if (m := r.missing_reason(metric))})


@dataclass(frozen=True)
class PrivacyResult:
    """One privacy evaluation (``ulrzoo privacy``): its folder and its ``privacy`` block."""

    folder: Path
    block: dict

    @property
    def label(self) -> str:
        s = self.block.get("set", {})
        return f"{s.get('data')} (n={s.get('n')})"


def is_privacy_results(results) -> bool:
    """A privacy evaluation's results.json: a ``privacy`` block with rows, and no run."""
    return (isinstance(results, dict) and "run" not in results and isinstance(results.get("privacy"), dict)
            and isinstance(results["privacy"].get("rows"), list))


def is_deploy_results(results) -> bool:
    """A deployment bench's results.json (``ulrzoo bench deploy=true out=``): a ``deploy`` block with rows."""
    return (isinstance(results, dict) and "run" not in results and isinstance(results.get("deploy"), dict)
            and isinstance(results["deploy"].get("rows"), list))


def run_p_non(privacy: list[PrivacyResult]) -> dict[Path, dict]:
    """{run folder (resolved): {"P_non", "evaluator", "from", "segmentation"}} for every SR row whose model is a
    run folder or a run's weights.pt; the readability-aware VLM's P-non when measured, else the offline readers'.
    ``segmentation`` is the model's zero-shot mIoU / mAcc on the same privacy set (None without its labels)."""
    out: dict[Path, dict] = {}
    for res in privacy:
        for row in res.block["rows"]:
            model = row.get("model_dir") or row.get("model")
            if row.get("source") != "sr" or not model:
                continue
            path = Path(model)
            folder = (path if path.is_dir() else path.parent).resolve()
            for evaluator in TABLE8_PREFERENCE:
                whole = ((row.get("p_non") or {}).get(evaluator) or {}).get("all") or {}
                value = whole.get("p_non")
                if isinstance(value, (int, float)):
                    out[folder] = {"P_non": float(value), "ci95": whole.get("ci95"), "n": whole.get("n"),
                                   "evaluator": evaluator, "from": display_path(res.folder),
                                   "segmentation": row.get("segmentation")}
                    break
    return out


@dataclass
class Collection:
    """Everything the report reads: the records, the privacy evaluations, and what was skipped and why."""

    records: list[Record]
    unfinished: list[Path]
    notes: list[str]
    privacy: list[PrivacyResult] = field(default_factory=list)
    deploy: list[dict] = field(default_factory=list)   # deployment bench results (each with its "_path")


def match_entry(result: RunResult, zoo: dict[str, ZooEntry]) -> ZooEntry | None:
    """The run's zoo entry: run.zoo when set (and known), else the entry with the same identity overrides."""
    name = result.run.get("zoo")
    if name and name in zoo:
        return zoo[name]
    return match_run(result.run.get("overrides") or [], zoo)


def group(results: list[RunResult], zoo: dict[str, ZooEntry]) -> tuple[list[Record], list[str]]:
    """Records in zoo order (then unmatched runs), and notes on what was left out (unmatched stages, unknown names)."""
    records: dict[tuple, Record] = {}
    notes: list[str] = []
    stages: list[str] = []  # stage results (hr_seg, sr_pretrain caches) that are no zoo entry
    for result in results:
        entry = match_entry(result, zoo)
        zoo_name = result.run.get("zoo")
        if zoo_name and zoo_name not in zoo:
            notes.append(f"{result.folder}: run.zoo={zoo_name!r} is not in the zoo; "
                         f"matched {'to ' + entry.name if entry else 'by overrides to nothing'}")
        if entry is None and result.run.get("is_stage"):
            stages.append(result.run["pipeline"])
            continue
        method = entry.name if entry else ("other", result.run["pipeline"], result.run["seg"],
                                           tuple(sorted(run_identity(result.run.get("overrides") or []))))
        key = (method, result.kind, result.data, result.scale, result.degrade_test)
        records.setdefault(key, Record(entry, result.kind, result.data, result.scale,
                                       degrade_test=result.degrade_test)).runs.append(result)
    if stages:
        kinds = ", ".join(f"{stages.count(k)} {k}" for k in sorted(set(stages)))
        notes.append(f"left out {len(stages)} stage result(s) that are no zoo entry ({kinds})")
    order = {name: i for i, name in enumerate(zoo)}
    ranked = sorted(records.values(), key=lambda r: (order.get(r.name, len(order)), r.label, r.kind,
                                                     str(r.data), str(r.scale), str(r.degrade_test)))
    for record in ranked:
        record.runs.sort(key=lambda r: (str(r.seed), str(r.folder)))
    return ranked, notes


def collect(dirs: list[str | os.PathLike], zoo: dict[str, ZooEntry] | None = None) -> Collection:
    """Find, load and group every finished run under `dirs`."""
    zoo = load_zoo() if zoo is None else zoo
    paths, unfinished = find_results(dirs)
    runs, privacy, deploy, skipped = [], [], [], []
    for path in paths:
        try:
            raw = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            raw = None   # load_run reports it
        if is_privacy_results(raw):
            privacy.append(PrivacyResult(path.parent, raw["privacy"]))
        elif isinstance(raw, dict) and "run" not in raw and isinstance(raw.get("attack"), dict):
            skipped.append(f"{path.parent}: a privacy attacker's training result (scored by python -m "
                           "ulrzoo.privacy attack=FOLDER, not a table row itself)")
        elif is_deploy_results(raw):
            deploy.append({**raw, "_path": str(path)})
        elif isinstance(raw, dict) and "run" not in raw and isinstance(raw.get("nav"), dict):
            continue   # a navigation evaluation: Table 9 reads it (ulrzoo.report.nav), it is no run
        else:
            runs.append(load_run(path))
    # A run's P-non (Table 8) comes from the privacy evaluation that scored its SR output, unless the run's
    # own results.json already carries one.
    scores = run_p_non(privacy)
    for run in runs:
        score = scores.get(run.folder.resolve())
        if score is not None and run.results.get("privacy") is None:
            run.results["privacy"] = score
    records, notes = group(runs, zoo)
    return Collection(records=records, unfinished=unfinished, notes=skipped + notes, privacy=privacy, deploy=deploy)
