"""Config plumbing: resolvers, composing a config outside the CLI, and the checks that fail early.

The config tree itself lives in `conf/` at the repository root.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
PIPELINES = ("pp", "sr_pp", "mmt_sr", "mmt_seg", "fjl", "ours")
STAGES = ("hr_seg", "sr_pretrain")


class ConfigError(ValueError):
    """An incompatible or incomplete configuration; the message names the keys involved."""


def _div(a, b) -> int:
    a, b = int(a), int(b)
    if b <= 0 or a % b:
        raise ConfigError(f"{a} is not a multiple of {b} (scale.hr must be a multiple of scale.sr_in)")
    return a // b


def _tag(override_dirname: str) -> str:
    """Run-folder suffix for the overrides that change a run (empty when there are none)."""
    if not override_dirname:
        return ""
    tag = re.sub(r"[^A-Za-z0-9_.,=+-]", "_", override_dirname)
    if len(tag) > 100:  # file names stop at 255 bytes: keep a readable head and a hash of the whole
        tag = f"{tag[:60]}...{hashlib.sha1(override_dirname.encode()).hexdigest()[:10]}"
    return "/" + tag


def _if(condition, then, otherwise):
    return then if condition in (True, "true", "True", 1) else otherwise


def _weight(key, *, _root_):
    """`${ulrzoo_weight:KEY}`: the local path of a pretrained file (see ulrzoo.weights)."""
    from ulrzoo.weights import resolve_weight_path  # lazy: ulrzoo.weights imports this module

    return resolve_weight_path(key, _root_)


def _weight_key(key):
    """`${ulrzoo_weight_key:KEY}`: KEY itself (ulrzoo.weights uses it to read which file a config asks for)."""
    return key


def register_resolvers() -> None:
    for name, fn in (("ulrzoo_div", _div), ("ulrzoo_tag", _tag), ("ulrzoo_if", _if), ("ulrzoo_weight", _weight),
                     ("ulrzoo_weight_key", _weight_key)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


register_resolvers()


def choices(group: str) -> list[str]:
    """The options of a config group, from the files in conf/<group>/."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def compose(overrides: list[str]) -> DictConfig:
    """Compose `conf/config.yaml` with CLI-style overrides, inside or outside a Hydra app."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return hydra_compose(config_name="config", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=list(overrides))


def check_choices(cfg: DictConfig) -> None:
    """`pipeline` and `seg` must be chosen; say how and list the valid names."""
    missing = [g for g in ("pipeline", "seg") if OmegaConf.is_missing(cfg, g)]
    if missing:
        lines = [f"missing choice: {', '.join('+' + g + '=NAME' for g in missing)}"]
        lines.append(f"  +pipeline: {', '.join(PIPELINES)}   (stages, trained on demand: {', '.join(STAGES)})")
        lines.append(f"  +seg: {', '.join(choices('seg'))}")
        lines.append("example: python -m ulrzoo +pipeline=fjl +seg=sam")
        raise ConfigError("\n".join(lines))


def validate(cfg: DictConfig) -> None:
    """Fail before any work on combinations that cannot run, naming the keys."""
    check_choices(cfg)
    p, seg = cfg.pipeline, cfg.seg
    if seg.get("unavailable"):
        raise ConfigError(f"seg={seg.name}: {seg.unavailable}")
    if cfg.data.get("depth") and seg.get("rgb_only", True):
        raise ConfigError(f"data.depth=true feeds a depth stream, but seg={seg.name} is RGB-only; "
                          "use +seg=dformer or set data.depth=false")
    if seg.get("depth_source") == "depth" and not cfg.data.get("depth"):
        raise ConfigError("seg.depth_source=depth needs depth in the data: set data.depth=true")
    valid = {"sr_from": ("identity", "bicubic", "init", "stage"), "seg_from": ("none", "init", "stage"),
             "input": ("hr", "lr")}
    for key, options in valid.items():
        if p[key] not in options:
            raise ConfigError(f"pipeline.{key}={p[key]!r} is not one of {options}")
    for part in p.train:
        if part not in ("sr", "seg"):
            raise ConfigError(f"pipeline.train lists {part!r}; trainable parts are 'sr' and 'seg'")
        if p[part + "_from"] in ("none", "identity", "bicubic"):
            raise ConfigError(f"pipeline.train includes {part!r} but pipeline.{part}_from={p[part + '_from']!r} has nothing to train")
    weights = {k: float(v) for k, v in p.weights.items()}
    alpha = float(p.alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ConfigError(f"pipeline.alpha={alpha} must lie in [0, 1]")
    if alpha > 0 and p.seg_from == "none":
        raise ConfigError(f"pipeline.alpha={alpha} weights a CE loss but pipeline.seg_from='none' has no segmenter")
    unknown = set(weights) - {"l1", "l2", "fea", "percep", "adv"}
    if unknown:
        raise ConfigError(f"pipeline.weights has unknown terms {sorted(unknown)}; known: l1, l2, fea, percep, adv")
    if (weights.get("fea") or weights.get("percep")) and cfg.get("afe") is None:
        raise ConfigError("pipeline.weights.fea/percep > 0 needs a feature extractor, but afe=null; set afe=vgg|agglomerative|timm|radio")
    if weights.get("adv") and cfg.get("disc") is None:
        raise ConfigError("pipeline.weights.adv > 0 needs a discriminator, but disc=null; set disc=rgb|sad")
    if cfg.get("disc") is not None and int(cfg.disc.num_classes) not in (0, int(cfg.num_classes)):
        raise ConfigError(f"disc.num_classes={cfg.disc.num_classes} must be 0 (RGB) or num_classes={cfg.num_classes} (SAD)")
    if cfg.get("disc") is not None and int(cfg.disc.num_classes) > 0 and p.seg_from == "none":
        raise ConfigError("disc=sad conditions on the segmentation, but pipeline.seg_from='none'")
    any_sr_loss = any(weights.values()) and alpha < 1.0
    if p.train and not any_sr_loss and alpha == 0.0:
        raise ConfigError(f"pipeline {p.name} trains {list(p.train)} but every loss weight is 0")
    if "sr" in p.train and not any_sr_loss and p.seg_from == "none":
        raise ConfigError("pipeline.train has 'sr' but no loss reaches it")
    lr_size, hr = int(cfg.degrade.lr_size), int(cfg.scale.hr)
    if lr_size >= hr:
        raise ConfigError(f"degrade.lr_size={lr_size} must be smaller than scale.hr={hr}")
    if p.sr_from in ("init", "stage"):
        _div(cfg.scale.hr, cfg.scale.sr_in)
        scale = int(cfg.scale.hr) // int(cfg.scale.sr_in)
        if scale & (scale - 1):
            raise ConfigError(f"scale.hr/scale.sr_in = {scale} must be a power of two for the RRDB generator")
    from ulrzoo.weights import check_weights  # last: only a config that can run needs its files

    check_weights(cfg)
