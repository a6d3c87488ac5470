"""The data a model file is scored on: its config (``eval_config``: the user's data overrides on the model's own
pipeline, sizes, degradation and depth input) and that data's identity (``data_key``). ``ulrzoo eval``
(``ulrzoo.train.evaluate``) and the deploy parity checks read it. Torch-free: the model is any object with the
attributes of ``ulrzoo.inference.checkpoint.LoadedModel`` (``run``, ``config``, ``pipeline``, ``seg_name``,
``use_depth``)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.compose import CONF_DIR, compose
from ulrzoo.config.identity import MODEL_ROOTS, override_root
from ulrzoo.config.validation import check_overrides
from ulrzoo.core.errors import ConfigError

if TYPE_CHECKING:   # a type only: config stays below inference
    from ulrzoo.inference.checkpoint import LoadedModel


def eval_config(model: LoadedModel, overrides: list[str], degrade_test: str | None = None) -> DictConfig:
    """The config that describes the data for this model: the user's data overrides on the model's own
    pipeline, backbone, image sizes, degradation and depth input (which the overrides cannot change); with
    ``degrade_test``, the data's frames come from that conf/degrade config at the model's LR size."""
    scale = model.run.get("scale", "paper") if model.config is None else model.config["scale"]["name"]
    base = [f"+pipeline={model.pipeline}", f"+seg={model.seg_name}", f"scale={scale}"]
    banned = [o for o in overrides if override_root(o) in MODEL_ROOTS]
    if banned:
        raise ConfigError(f"eval: {banned} would change the model; the degradation and sizes are the model's own "
                          f"(overrides of {', '.join(sorted(MODEL_ROOTS))} are refused)")
    if model.use_depth and not any(o.split("=", 1)[0].lstrip("+") == "data.depth" for o in overrides):
        base.append("data.depth=true")  # an RGB-D model is scored on RGB-D data
    cfg = compose(base + overrides)
    check_overrides(cfg, overrides)  # a `+data.typo=1` is read by nothing: refuse it, naming the nearest keys
    if model.config is not None:  # a run: its exact sizes and degradation
        OmegaConf.set_struct(cfg, False)
        cfg.scale = OmegaConf.create(model.config["scale"])
        cfg.degrade = OmegaConf.create(model.config["degrade"])
    if degrade_test:
        file = CONF_DIR / "degrade" / f"{degrade_test}.yaml"
        if not file.is_file():
            names = sorted(p.stem for p in file.parent.glob("*.yaml"))
            raise ConfigError(f"degrade_test={degrade_test}: no {file}; choose one of {', '.join(names)}")
        node = OmegaConf.load(file)
        node.lr_size = int(cfg.degrade.lr_size)   # the model's frame size
        OmegaConf.set_struct(cfg, False)
        cfg.data.degradation = node
    return cfg


# data keys that change only the speed of a test pass, never its numbers
_SPEED_ONLY = frozenset({"batch_size", "eval_batch_size", "num_workers", "pin_memory", "persistent_workers"})


def data_key(cfg: DictConfig) -> str:
    """The data's identity: sha256 of the resolved data config (dataset, folders, label map, splits, depth),
    with folders as absolute paths (``./x`` and ``/abs/x`` are the same data) and the speed-only keys left out."""
    spec = OmegaConf.to_container(cfg.data, resolve=True)

    def norm(value):
        if isinstance(value, dict):
            return {k: norm(v) for k, v in value.items() if k not in _SPEED_ONLY}
        if isinstance(value, list):
            return [norm(v) for v in value]
        if isinstance(value, str) and ("/" in value or value.startswith(".")) and Path(value).exists():
            return str(Path(value).resolve())
        return value

    return hashlib.sha256(json.dumps(norm(spec), sort_keys=True, default=str).encode()).hexdigest()
