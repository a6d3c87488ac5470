"""conf/nav/default.yaml plus ``key=value`` overrides (OmegaConf dot-list), with unknown keys refused."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ulrzoo.errors import ConfigError

NAV_CONFIG = Path(__file__).resolve().parents[2] / "conf" / "nav" / "default.yaml"


def load_nav_config(overrides: list[str] | None = None) -> DictConfig:
    """The navigation settings with ``overrides`` such as ``algorithm.max_steps=300`` applied."""
    cfg = OmegaConf.load(NAV_CONFIG)
    OmegaConf.set_struct(cfg, True)
    try:
        return OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides or [])))
    except Exception as err:   # omegaconf raises several types for unknown keys / bad values
        raise ConfigError(f"nav: bad override in {list(overrides or [])}: {err}; the keys are those of "
                          f"{NAV_CONFIG} (algorithm.*, robot.*, world.*, render.*, protocol.*)") from None
