"""Dashboards: CSV always, wandb (offline unless configured online), TensorBoard on request; each logger built by
instantiate from `conf/logger` (`logger.build`)."""

from __future__ import annotations

import hashlib
import netrc
import os
from pathlib import Path

from hydra.utils import get_class, instantiate
from lightning.pytorch.loggers import Logger
from omegaconf import DictConfig, OmegaConf


def wandb_mode(configured: str | None) -> str:
    """Explicit setting, else WANDB_MODE, else online only when an API key is configured."""
    if configured:
        return str(configured)
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    if os.environ.get("WANDB_API_KEY"):
        return "online"
    try:
        if netrc.netrc().authenticators("api.wandb.ai"):
            return "online"
    except (FileNotFoundError, netrc.NetrcParseError, OSError):
        pass
    return "offline"


def wandb_names(cfg: DictConfig) -> tuple[str, str]:
    """(group, name) of the wandb run: `logger.wandb.group/name` when set (a sweep sets both), else derived
    from the zoo entry (or pipeline-seg), the scale and the seed."""
    w = cfg.logger.wandb
    who = cfg.get("zoo") or cfg.get("run_name") or "run"
    scale = cfg.scale.name
    group = w.get("group") or f"{who}-{scale}"
    name = w.get("name") or f"{who}-{scale}-seed{cfg.seed}"
    return str(group), str(name)


def make_loggers(cfg: DictConfig, run_dir: Path, group: str | None = None) -> list[Logger]:
    """The dashboards ``logger.csv`` / ``logger.tensorboard`` / ``logger.wandb.enabled`` switch on, each built
    by instantiate from ``logger.build`` (wandb named by `wandb_names`; `group` when given wins, e.g. for
    stages; one folder is one wandb run, so a resume continues it)."""
    log_dir, build = str(run_dir / "logs"), cfg.logger.build
    loggers: list[Logger] = []
    if cfg.logger.get("csv", True):
        loggers.append(instantiate(build.csv, save_dir=log_dir))
    if cfg.logger.tensorboard:
        loggers.append(instantiate(build.tensorboard, save_dir=log_dir))
    w = cfg.logger.wandb
    if w.enabled:
        default_group, name = wandb_names(cfg)
        # WandbLogger's own `config` argument collides with instantiate's first parameter: build it from its
        # class (the node's _target_) with the node's arguments instead.
        spec = OmegaConf.to_container(build.wandb, resolve=True)
        cls = get_class(spec.pop("_target_"))
        loggers.append(cls(
            **spec, name=name, group=group or default_group, save_dir=str(run_dir), mode=wandb_mode(w.mode),
            id=hashlib.sha1(str(run_dir.resolve()).encode()).hexdigest()[:16],  # same folder, same wandb run
            config=OmegaConf.to_container(cfg, resolve=True)))
    return loggers


def finish_wandb() -> None:
    """Close the wandb run if one is open (also after a failure, so offline files are complete)."""
    try:
        import wandb
    except ImportError:
        return
    if wandb.run is not None:
        wandb.finish()
