"""`python -m ulrzoo +pipeline=P +seg=S [overrides]`: train (if the recipe trains) and test one pipeline."""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from ulrzoo.config import CONF_DIR, ConfigError, check_choices
from ulrzoo.losses import NonFiniteLossError


def register_plugins() -> None:
    """Register ulrzoo's Hydra plugins (the zoo sweeper, the sweeps/ search path) explicitly.

    Hydra finds plugins by scanning the `hydra_plugins` namespace package, which a default
    (PEP 660) editable install hides from the scan outside the repository root; registering by
    hand works with every kind of install.
    """
    from hydra.core.plugins import Plugins

    plugins = Plugins.instance()  # scans hydra_plugins: registered already when the scan could see it
    if "hydra_plugins.ulrzoo_plugins.ZooSweeper" in plugins.class_name_to_class:
        return  # registering a second copy of the module's classes would break their super() calls
    from hydra_plugins.ulrzoo_plugins import UlrzooSweepsSearchPath, ZooSweeper

    for plugin in (ZooSweeper, UlrzooSweepsSearchPath):
        plugins.register(plugin)


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def cli(cfg: DictConfig) -> None:
    from ulrzoo.run import main  # heavy imports after the config is known to be usable

    hc = HydraConfig.get()
    try:
        check_choices(cfg)
        main(cfg, list(hc.overrides.task), hc.runtime.output_dir)
    except (ConfigError, NonFiniteLossError) as err:
        kind = "config error" if isinstance(err, ConfigError) else "training stopped"
        print(f"{kind}: {err}", file=sys.stderr)
        if hc.mode == RunMode.MULTIRUN:
            raise  # the launcher records this job as failed; exiting here would end the whole sweep
        sys.exit(2 if isinstance(err, ConfigError) else 1)


if __name__ == "__main__":
    register_plugins()
    cli()
