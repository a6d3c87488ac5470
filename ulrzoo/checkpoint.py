"""Self-describing model files: what a run saves, and loading any ulrzoo model file for predict and eval.

Two formats are read:
- ``ulrzoo-run-1``: a run's ``weights.pt``. It holds the trained parts (``sr``, ``seg``: what the stages
  hand on) plus the run's resolved config and identity, so the file alone rebuilds the networks and the
  run's own degradation (resize method, LR size, quantization).
- ``ulrzoo-inference-1``: the authors' released checkpoint after ``python -m ulrzoo.convert ulr2ss``;
  its preprocessing is the authors' PIL chain (``degradation.chain == "pil"``).

``load_checkpoint`` accepts either file, or a run folder (its ``weights.pt``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

from ulrzoo.convert import INFERENCE_FORMAT, build_seg, build_sr
from ulrzoo.data.degrade import Degradation
from ulrzoo.io import safe_torch_load
from ulrzoo.models.sr import BicubicUpsampler

RUN_FORMAT = "ulrzoo-run-1"
# Config keys that point a part at its *pretrained initialisation*: irrelevant once trained weights load,
# and the files need not exist where the model is used.
_INIT_KEYS = ("encoder_weights", "checkpoint", "weights")
# Config keys that describe a part to the framework, not constructor arguments.
_META_KEYS = ("name", "rgb_only", "unavailable", "in_size")


class CheckpointFormatError(ValueError):
    """The file is not a model file ulrzoo can load (wrong format, missing parts, weights that do not fit)."""


def instantiate_part(node: Mapping | DictConfig | None, *, drop_init: bool = False):
    """Build a config part (sr, seg, disc, afe, data...) without its framework-only keys.

    drop_init: null the pretrained-initialisation paths (trained weights are loaded afterwards).
    """
    if node is None:
        return None
    spec = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    for key in _META_KEYS:
        spec.pop(key, None)
    if drop_init:
        spec.update({key: None for key in _INIT_KEYS if key in spec})
    return instantiate(spec)


def build_sr_part(cfg: Mapping | DictConfig, *, drop_init: bool = False) -> tuple[nn.Module, int | None]:
    """The pipeline's SR step and the size its input is upsampled to first (None: no SR network)."""
    p = cfg["pipeline"]
    if p["sr_from"] == "identity":
        return nn.Identity(), None
    if p["sr_from"] == "bicubic":
        return BicubicUpsampler(out_size=int(cfg["scale"]["hr"])), None
    return instantiate_part(cfg["sr"], drop_init=drop_init), int(cfg["sr"]["in_size"])


def run_identity(cfg: DictConfig, overrides: list[str] | None) -> dict[str, Any]:
    """Who a run is: pipeline, backbone, scale, seed, data, zoo entry and its overrides."""
    return {"pipeline": str(cfg.pipeline.name), "seg": str(cfg.seg.name), "scale": str(cfg.scale.name),
            "seed": int(cfg.seed), "data": cfg.data.get("name"), "zoo": cfg.get("zoo"),
            "is_stage": bool(cfg.pipeline.is_stage), "overrides": list(overrides or [])}


def run_weights_file(parts: Mapping[str, Mapping], cfg: DictConfig, overrides: list[str] | None) -> dict[str, Any]:
    """The content of a run's weights.pt: trained parts + resolved config + identity (plain types only)."""
    return {"format": RUN_FORMAT, **parts, "config": OmegaConf.to_container(cfg, resolve=True),
            "run": run_identity(cfg, overrides)}


@dataclass
class LoadedModel:
    """Networks and preprocessing rebuilt from a model file.

    chain: "pil" (the authors' PIL bicubic chain, inference-1 files) or "ulrzoo" (``degradation``).
    """

    path: Path
    format: str
    sr: nn.Module
    seg: nn.Module | None
    sr_in: int | None
    hr_size: int
    lr_size: int
    chain: str
    degradation: Degradation | None
    pipeline: str
    seg_name: str
    config: dict | None = None
    run: dict = field(default_factory=dict)
    pil: dict = field(default_factory=dict)   # the authors' chain sizes (lr_size, sr_in, hr) when chain == "pil"


def _load_strict(part: nn.Module, state: Mapping, what: str, path: Path) -> None:
    try:
        part.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise CheckpointFormatError(f"{path}: the {what} weights do not fit the network its config builds: {err}") from err


def _from_run_file(path: Path, obj: Mapping) -> LoadedModel:
    cfg = obj.get("config")
    if not isinstance(cfg, Mapping) or "pipeline" not in cfg:
        raise CheckpointFormatError(f"{path}: {RUN_FORMAT} file without its run config")
    sr, sr_in = build_sr_part(cfg, drop_init=True)
    seg = None if cfg["pipeline"]["seg_from"] == "none" else instantiate_part(cfg["seg"], drop_init=True)
    for name, part in (("sr", sr), ("seg", seg)):
        if part is not None and any(True for _ in part.state_dict()):
            if name not in obj:
                raise CheckpointFormatError(f"{path}: no '{name}' weights (keys: {sorted(obj)})")
            _load_strict(part, obj[name], name, path)
    degradation = instantiate_part(cfg["degrade"])
    return LoadedModel(path=path, format=RUN_FORMAT, sr=sr.eval(), seg=None if seg is None else seg.eval(),
                       sr_in=sr_in, hr_size=int(cfg["scale"]["hr"]), lr_size=int(degradation.lr_size),
                       chain="ulrzoo", degradation=degradation, pipeline=str(cfg["pipeline"]["name"]),
                       seg_name=str(cfg["seg"]["name"]), config=dict(cfg), run=dict(obj.get("run") or {}))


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
    run = {"pipeline": obj.get("pipeline", "ours"), "seg": "deeplab", "scale": "paper", "source": obj.get("source")}
    return LoadedModel(path=path, format=INFERENCE_FORMAT, sr=models["sr"].eval(), seg=models["seg"].eval(),
                       sr_in=int(degradation["sr_in"]), hr_size=int(degradation["hr"]),
                       lr_size=int(degradation["lr_size"]), chain="pil", degradation=None,
                       pipeline=str(obj.get("pipeline", "ours")), seg_name="deeplab", run=run, pil=degradation)


def _weights_of_run_folder(folder: Path) -> Path:
    """A run folder's weights.pt; a stage run's folder names them in results.json (they stay in the stage cache)."""
    if (folder / "weights.pt").is_file():
        return folder / "weights.pt"
    results = folder / "results.json"
    if results.is_file():
        weights = (json.loads(results.read_text()).get("checkpoints") or {}).get("weights")
        if weights and Path(weights).is_file():
            return Path(weights)
    raise FileNotFoundError(f"{folder} is a folder without weights.pt; pass a finished run's folder "
                            "(it has results.json and weights.pt) or a model file")


def load_checkpoint(path: str | Path) -> LoadedModel:
    """Load a run folder, a run's weights.pt or an inference checkpoint (weights-only) into eval-mode networks."""
    path = Path(path)
    if path.is_dir():
        path = _weights_of_run_folder(path)
    obj = safe_torch_load(path)
    fmt = obj.get("format") if isinstance(obj, Mapping) else None
    if fmt == RUN_FORMAT:
        return _from_run_file(path, obj)
    if fmt == INFERENCE_FORMAT:
        return _from_inference_file(path, obj)
    hint = ""
    if isinstance(obj, Mapping) and "gen_state_dict" in obj:
        hint = (" It looks like the authors' raw joint checkpoint: convert it first with "
                f"`python -m ulrzoo.convert ulr2ss {path} OUT.pt`.")
    elif isinstance(obj, Mapping) and "state_dict" in obj and "pytorch-lightning_version" in obj:
        hint = " It is a Lightning training checkpoint: pass the run's weights.pt (or its folder) instead."
    elif isinstance(obj, Mapping) and set(obj) <= {"sr", "seg"}:
        hint = " It is a weights.pt from before ulrzoo 0.2 (no config inside): rerun the run with retrain=true."
    raise CheckpointFormatError(f"{path} is neither an {RUN_FORMAT} nor an {INFERENCE_FORMAT} file "
                                f"(format: {fmt!r}).{hint}")
