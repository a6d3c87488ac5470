"""Self-describing model files: what a run saves, and loading any ulrzoo model file for predict and eval.

Two formats are read:
- ``ulrzoo-run-1``: a run's ``weights.pt``. It holds the trained parts (``sr``, ``seg``: what the stages
  hand on) plus the run's resolved config and identity, so the file alone rebuilds the networks and the
  run's own degradation (resize method, LR size, quantization).
- ``ulrzoo-inference-1``: the authors' released checkpoint after ``ulrzoo convert ulr2ss``;
  its preprocessing is the authors' PIL chain (``degradation.chain == "pil"``).

``load_checkpoint`` accepts either file, or a run folder (its ``weights.pt``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf
from torch import nn

from ulrzoo.config.plan import Plan
from ulrzoo.core.errors import CheckpointFormatError
from ulrzoo.core.io import MODEL_FILE_HINT, safe_torch_load
from ulrzoo.inference.model import Preprocess, ULRModel
from ulrzoo.inference.model_file import INFERENCE_FORMAT, RUN_FORMAT
from ulrzoo.inference.parts import build_seg, build_sr, build_sr_part, instantiate_part
from ulrzoo.models.sr import BicubicUpsampler


@dataclass
class LoadedModel:
    """A model file rebuilt: the deployable network, its preprocessing, and who it is.

    ``model`` runs in eval mode; ``preprocess.chain`` is "pil" (the authors' chain, inference-1 files) or
    "ulrzoo" (the run's own degradation).
    """

    path: Path
    format: str
    model: ULRModel
    preprocess: Preprocess
    pipeline: str
    seg_name: str
    config: dict | None = None
    run: dict = field(default_factory=dict)
    input: str = "lr"   # what the model was trained on: "lr", or "hr" for the HR segmenter stage (PP-384)

    # the parts and sizes, for callers that need them one by one
    sr = property(lambda self: self.model.sr)
    seg = property(lambda self: self.model.seg)
    sr_in = property(lambda self: self.model.sr_in_size)
    use_depth = property(lambda self: self.model.use_depth)
    hr_size = property(lambda self: self.preprocess.hr_size)
    lr_size = property(lambda self: self.preprocess.lr_size)
    chain = property(lambda self: self.preprocess.chain)
    degradation = property(lambda self: self.preprocess.degradation)


def _load_strict(part: nn.Module, state: Mapping, what: str, path: Path) -> None:
    try:
        part.load_state_dict(state, strict=True)
    except RuntimeError as err:
        # One line of bounded length: torch's message lists every key (11 kB for a renamed DeepLab).
        raise CheckpointFormatError(f"{path}: the {what} weights do not fit the network its config builds: "
                                    f"{_misfit(err)}") from err


def _misfit(err: RuntimeError, shown: int = 3, limit: int = 800) -> str:
    """torch's load_state_dict message on one bounded line: each key list as its count and first few keys, the
    first size mismatches, and any hint a model added (DFormer's stage norms) as it is."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    if lines and lines[0].startswith("Error(s) in loading state_dict"):
        lines = lines[1:]
    out, mismatches = [], []
    for line in lines:
        head, sep, rest = line.partition(" in state_dict: ")
        if sep:
            keys = re.findall(r'"([^"]*)"', rest)
            listed = ", ".join(keys[:shown]) + (", ..." if len(keys) > shown else "")
            out.append(f"{len(keys)} {head.lower().replace('key(s)', 'keys')} ({listed})")
        elif line.startswith("size mismatch for"):
            mismatches.append(line.rstrip("."))
        else:
            out.append(line)
    if mismatches:
        out.append(f"{len(mismatches)} size mismatches ({'; '.join(mismatches[:2])}"
                   f"{'; ...' if len(mismatches) > 2 else ''})")
    text = "; ".join(out)
    return text if len(text) <= limit else text[:limit] + " ..."


def _from_run_file(path: Path, obj: Mapping) -> LoadedModel:
    cfg = obj.get("config")
    if not isinstance(cfg, Mapping) or "pipeline" not in cfg:
        raise CheckpointFormatError(f"{path}: {RUN_FORMAT} file without its run config")
    plan = Plan.from_config(OmegaConf.create(dict(cfg)))
    sr, sr_in = build_sr_part(cfg, drop_init=True)
    seg = instantiate_part(cfg["seg"], drop_init=True) if plan.builds("seg") else None
    for name, part in (("sr", sr), ("seg", seg)):
        if part is not None and any(True for _ in part.state_dict()):
            if name not in obj:
                raise CheckpointFormatError(f"{path}: no '{name}' weights (keys: {sorted(obj)})")
            _load_strict(part, obj[name], name, path)
    degradation = instantiate_part(cfg["degrade"])
    if plan.recipe.input == "hr" and seg is not None:
        # A segmenter trained on HR images (the hr_seg stage) meets a ULR frame as PP does: the frame
        # bicubic-upsampled to the HR size (its input contract), never the 16x16 frame itself.
        sr, sr_in = BicubicUpsampler(out_size=int(cfg["scale"]["hr"])), None
    # out_size: logits at HR; a no-op for every model whose SR image is HR (all before sr=rrdb_native)
    model = ULRModel(sr, seg, sr_in, use_depth=plan.use_depth, out_size=int(cfg["scale"]["hr"])).eval()
    preprocess = Preprocess("ulrzoo", int(degradation.lr_size), int(cfg["scale"]["hr"]), sr_in, degradation)
    return LoadedModel(path=path, format=RUN_FORMAT, model=model, preprocess=preprocess,
                       pipeline=str(cfg["pipeline"]["name"]), seg_name=str(cfg["seg"]["name"]), config=dict(cfg),
                       run=dict(obj.get("run") or {}), input=plan.recipe.input)


def _from_inference_file(path: Path, obj: Mapping) -> LoadedModel:
    if obj.get("seg") != "deeplab":
        raise CheckpointFormatError(f"{path} has seg={obj.get('seg')!r}; inference files hold seg='deeplab' only")
    degradation = dict(obj["degradation"])
    if degradation.get("chain") != "pil":
        raise CheckpointFormatError(f"{path} has degradation chain {degradation.get('chain')!r}; only 'pil' "
                                    "(the authors' PIL bicubic chain) is defined for inference files")
    models = {}
    for part, build, args in (("sr", build_sr, obj["sr"]), ("seg", build_seg, obj["seg_args"])):
        models[part] = build(args)
        _load_strict(models[part], obj["weights"][part], part, path)
    sr_in = int(degradation["sr_in"])
    run = {"pipeline": obj.get("pipeline", "ours"), "seg": "deeplab", "scale": "paper", "source": obj.get("source")}
    model = ULRModel(models["sr"], models["seg"], sr_in, out_size=int(degradation["hr"])).eval()   # SR is HR: no-op
    return LoadedModel(path=path, format=INFERENCE_FORMAT, model=model,
                       preprocess=Preprocess("pil", int(degradation["lr_size"]), int(degradation["hr"]), sr_in),
                       pipeline=str(obj.get("pipeline", "ours")), seg_name="deeplab", run=run)


def _lexically_under(path: Path, folder: Path) -> Path | None:
    """`path` relative to `folder` when it lies inside it as written (no file system look-up), else None."""
    try:
        return path.relative_to(folder)
    except ValueError:
        return None


def _is_folder_written_in(folder: Path, written_in: str) -> bool:
    """Whether `folder` is where the run wrote it (a relative record: the folder's path ends with it)."""
    here, then = folder.resolve(), Path(written_in)
    if then.is_absolute():
        return here == then.resolve()
    return len(here.parts) >= len(then.parts) and here.parts[-len(then.parts):] == then.parts


def _recorded_candidates(recorded: str, folder: Path, written_in: str | None) -> list[Path]:
    """Where a path stored in results.json can be now. An absolute path is itself; a relative one was relative
    to the directory the run was started from, which is the folder's ancestor that `written_in` (the run's
    own recorded, relative folder) leads down from, else the current directory."""
    path = Path(recorded)
    if path.is_absolute():
        return [path]
    found = []
    if written_in and not Path(written_in).is_absolute():
        parts = Path(written_in).parts
        here = folder.resolve()
        if len(here.parts) > len(parts) and here.parts[-len(parts):] == parts:
            found.append(here.parents[len(parts) - 1] / path)
    return found + [Path.cwd() / path]


def _weights_of_run_folder(folder: Path) -> Path:
    """A run folder's weights.pt; a stage run's folder names them in results.json (they stay in the stage cache).

    Paths in results.json that point into the folder the run was written in are resolved against this
    folder, never followed back to the original: a copied folder without weights.pt is refused, naming
    both paths, instead of silently loading another folder's weights.
    """
    own = folder / "weights.pt"
    if own.is_file():
        return own
    results_file = folder / "results.json"
    if not results_file.is_file():
        raise FileNotFoundError(f"{folder} is a folder without weights.pt; pass a finished run's folder "
                                "(it has results.json and weights.pt) or a model file")
    try:
        results = json.loads(results_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointFormatError(f"{results_file} is not valid JSON ({err}); pass the run's weights.pt "
                                    "instead, or rerun the run") from err
    if not isinstance(results, Mapping):
        raise CheckpointFormatError(f"{results_file} is not a run's results (a JSON object); pass a weights file")
    written_in = (results.get("run") if isinstance(results.get("run"), Mapping) else {}).get("dir")
    recorded = (results.get("checkpoints") if isinstance(results.get("checkpoints"), Mapping) else {}).get("weights")
    stage = results.get("stage") if isinstance(results.get("stage"), Mapping) else None
    if not recorded:
        raise FileNotFoundError(f"{own} is missing and {results_file} names no weights; pass a finished run's "
                                "folder (it has results.json and weights.pt) or a model file")
    inside = _lexically_under(Path(recorded), Path(written_in)) if written_in else None
    if inside is not None:  # the run's own file: it must be in this folder
        here = folder / inside
        if here.is_file():
            return here
        origin = "" if _is_folder_written_in(folder, written_in) else \
            f" (it was written in {written_in}; this folder is a copy of it)"
        raise FileNotFoundError(f"{here} is missing: its results.json names the run's weights {recorded}{origin}. "
                                "A run folder loads only its own weights: copy weights.pt along with it, or pass "
                                "the weights file itself as ckpt=")
    if stage is not None:  # a stage run: its weights legitimately live in the stage cache
        names = list(dict.fromkeys(str(p) for p in (stage.get("weights"), recorded) if p))
        for name in names:
            for candidate in _recorded_candidates(name, folder, written_in):
                if candidate.is_file():
                    return candidate
        raise FileNotFoundError(f"{folder} is the run folder of stage {stage.get('name')!r}, whose weights stay in "
                                f"the stage cache: {' or '.join(names)} does not exist (the cache was moved or "
                                f"cleared), and {own} is not there either. Rerun the stage run to train it into "
                                "the cache again, or pass a weights file as ckpt=")
    raise FileNotFoundError(f"{own} is missing, and its results.json names weights outside the folder it was "
                            f"written in ({recorded}, not under {written_in}); a run folder loads only its own "
                            "weights: copy weights.pt along with it, or pass the weights file itself as ckpt=")


def load_checkpoint(path: str | Path) -> LoadedModel:
    """Load a run folder, a run's weights.pt or an inference checkpoint (weights-only) into eval-mode networks."""
    path = Path(path)
    if path.is_dir():
        path = _weights_of_run_folder(path)
    if path.suffix.lower() == ".onnx" and path.is_file():   # an exported graph: torch.load's "re-export it" is wrong
        raise CheckpointFormatError(
            f"{path} is an exported ONNX graph, not an ulrzoo model file: pass the run it was exported from "
            "(its folder or weights.pt; predict's backend=onnx exports and runs that run's ONNX graph itself), "
            "or run this file with onnxruntime (onnxruntime.InferenceSession)")
    obj = safe_torch_load(path, hint=MODEL_FILE_HINT)  # not training: retrain=true is no remedy here
    fmt = obj.get("format") if isinstance(obj, Mapping) else None
    if fmt == RUN_FORMAT:
        return _from_run_file(path, obj)
    if fmt == INFERENCE_FORMAT:
        return _from_inference_file(path, obj)
    hint = ""
    if isinstance(obj, Mapping) and "gen_state_dict" in obj:
        hint = (" It looks like the authors' raw joint checkpoint: convert it first with "
                f"`ulrzoo convert ulr2ss {path} OUT.pt`.")
    elif isinstance(obj, Mapping) and "state_dict" in obj and "pytorch-lightning_version" in obj:
        hint = " It is a Lightning training checkpoint: pass the run's weights.pt (or its folder) instead."
    elif isinstance(obj, Mapping) and set(obj) <= {"sr", "seg"}:
        hint = " It is a weights.pt from before ulrzoo 0.2 (no config inside): rerun the run with retrain=true."
    raise CheckpointFormatError(f"{path} is neither an {RUN_FORMAT} nor an {INFERENCE_FORMAT} file "
                                f"(format: {fmt!r}).{hint}")
