"""The checks a run makes before any work: choices made, parts compatible, sizes consistent, files present.

Composing lives in ulrzoo.compose, the recipe's own consistency in ulrzoo.plan; the names below are
re-exported so that ``from ulrzoo.config import compose, ConfigError`` keeps working.
"""

from __future__ import annotations

import warnings

from omegaconf import DictConfig, OmegaConf

from ulrzoo.compose import CONF_DIR, choices, compose  # noqa: F401  (re-exported)
from ulrzoo.errors import ConfigError, unseen_keys
from ulrzoo.plan import PIPELINES, STAGES, Plan
from ulrzoo.weights.lookup import WeightNeed, missing_lines, needed_weights, weight_settings

__all__ = ["CONF_DIR", "ConfigError", "PIPELINES", "STAGES", "check_choices", "check_weights", "choices",
           "compose", "validate"]


def check_choices(cfg: DictConfig) -> None:
    """`pipeline` and `seg` must be chosen; say how and list the valid names."""
    missing = [g for g in ("pipeline", "seg") if OmegaConf.is_missing(cfg, g)]
    if missing:
        lines = [f"missing choice: {', '.join('+' + g + '=NAME' for g in missing)}"]
        lines.append(f"  +pipeline: {', '.join(PIPELINES)}   (stages, trained on demand: {', '.join(STAGES)})")
        lines.append(f"  +seg: {', '.join(choices('seg'))}")
        lines.append("example: python -m ulrzoo +pipeline=fjl +seg=sam")
        raise ConfigError("\n".join(lines))


def check_weights(cfg: DictConfig, plan: Plan | None = None) -> list[WeightNeed]:
    """Check that every pretrained file the run needs is here, before anything trains.

    Missing files with ``weights.allow_random=false`` (the paper scale): one ConfigError listing them all
    with how to obtain each. With ``weights.allow_random=true`` (the quick scale): one warning listing the
    files not yet reported in this process. Either way the resolver gave the models None for those files,
    so the models themselves stay quiet. Returns the needs.
    """
    plan = plan or Plan.from_config(cfg)
    needs = needed_weights(cfg, plan.config_parts)
    missing = [n for n in needs if n.missing]
    if not missing:
        return needs
    weights_dir, search_caches, allow_random = weight_settings(cfg)
    searched = f"{weights_dir}" + (" and the torch hub / Hugging Face caches" if search_caches else "")
    if not allow_random:
        raise ConfigError("\n".join(
            [f"{len(missing)} pretrained file(s) missing (looked in {searched}):", *missing_lines(missing, weights_dir),
             "Put them there (paths.weights_dir / $ULRZOO_WEIGHTS), or set weights.allow_random=true to start "
             "those parts from random weights. List them with: python -m ulrzoo.weights <the run's overrides>"]))
    new = set(unseen_keys(("ulrzoo.weights", n.key) for n in missing))
    fresh = [n for n in missing if ("ulrzoo.weights", n.key) in new]
    if fresh:
        warnings.warn("\n".join(
            [f"{len(fresh)} pretrained file(s) not found (looked in {searched}); these parts start from RANDOM "
             "weights (weights.allow_random=true):", *missing_lines(fresh, weights_dir)]), UserWarning, stacklevel=3)
    return needs


def validate(cfg: DictConfig, overrides=()) -> Plan:
    """Fail before any work on combinations that cannot run, naming the keys; returns the run's plan."""
    check_choices(cfg)
    seg = cfg.seg
    if seg.get("unavailable"):
        raise ConfigError(f"seg={seg.name}: {seg.unavailable}")
    if cfg.data.get("depth") and seg.get("rgb_only", True):
        raise ConfigError(f"data.depth=true feeds a depth stream, but seg={seg.name} is RGB-only; "
                          "use +seg=dformer or set data.depth=false")
    if seg.get("depth_source") == "depth" and not cfg.data.get("depth"):
        raise ConfigError("seg.depth_source=depth needs depth in the data: set data.depth=true")
    plan = Plan.from_config(cfg, overrides)
    lr_size, hr = int(cfg.degrade.lr_size), int(cfg.scale.hr)
    if lr_size >= hr:
        raise ConfigError(f"degrade.lr_size={lr_size} must be smaller than scale.hr={hr}")
    if plan.sr_in is not None:
        if hr % plan.sr_in:
            raise ConfigError(f"{hr} is not a multiple of {plan.sr_in} (scale.hr must be a multiple of scale.sr_in)")
        factor = hr // plan.sr_in
        if factor & (factor - 1):
            raise ConfigError(f"scale.hr/scale.sr_in = {factor} must be a power of two for the RRDB generator")
    check_weights(cfg, plan)  # last: only a config that can run needs its files
    return plan
