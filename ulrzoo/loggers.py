"""Dashboards: CSV always, wandb (offline unless configured online), TensorBoard on request."""

from __future__ import annotations

import hashlib
import netrc
import os
from pathlib import Path

from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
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
    """CSV (+ TensorBoard) (+ wandb, named by `wandb_names`; `group` when given wins, e.g. for stages)."""
    log_dir = run_dir / "logs"
    # version=None picks the next free version_N: a resumed run adds a folder instead of overwriting the first
    loggers: list[Logger] = [CSVLogger(str(log_dir), name="csv")]
    if cfg.logger.tensorboard:
        loggers.append(TensorBoardLogger(str(log_dir), name="tensorboard"))
    w = cfg.logger.wandb
    if w.enabled:
        from lightning.pytorch.loggers import WandbLogger

        default_group, name = wandb_names(cfg)
        loggers.append(WandbLogger(
            project=w.project, entity=w.entity, name=name, group=group or default_group,
            save_dir=str(run_dir), mode=wandb_mode(w.mode),
            id=hashlib.sha1(str(run_dir.resolve()).encode()).hexdigest()[:16],  # same folder, same wandb run
            resume="allow", config=OmegaConf.to_container(cfg, resolve=True), log_model=False,
        ))
    return loggers


def finish_wandb() -> None:
    """Close the wandb run if one is open (also after a failure, so offline files are complete)."""
    try:
        import wandb
    except ImportError:
        return
    if wandb.run is not None:
        wandb.finish()
