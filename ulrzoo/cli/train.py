"""`ulrzoo train +pipeline=P +seg=S [overrides]` (or `ulrzoo +pipeline=P ...`, `python -m ulrzoo ...`): train (if the
recipe trains) and test one pipeline. Hydra composes ulrzoo/conf; `--help` shows its config groups.

Bad input ends in one line on stderr, before anything trains: a config error (exit 2), or a folder the run
cannot write, named with the setting that moves it (exit 1).
"""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.compose import compose
from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import (
    CONF_DIR,
    PATH_SETTINGS,
    ConfigError,
    check_choices,
    check_overrides,
    check_writable,
    folder_message,
)
from ulrzoo.train.losses import NonFiniteLossError

# Hydra's own flags that take no value and do not change the composed config (any other flag: no pre-flight).
_PLAIN_FLAGS = ("-m", "--multirun", "-r", "--run", "--resolve")
_NOT_WRITABLE = (errno.EACCES, errno.EPERM, errno.EROFS)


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


def preflight(argv: list[str]) -> str | None:
    """The one-line error for an output or cache folder this process cannot write, or None.

    Runs before Hydra: Hydra makes the run folder under paths.output_dir before the task starts, so a
    read-only one would otherwise end in Hydra's PermissionError traceback. Anything this check cannot
    compose (a bad override, a sweep's `a,b` values, Hydra flags) is left to Hydra and validate to report.
    """
    if any(a.startswith("-") and a not in _PLAIN_FLAGS for a in argv):
        return None
    overrides = [a for a in argv if not a.startswith("-") and not a.lstrip("+~").startswith("hydra")]
    settings = ["paths.output_dir"]
    try:
        cfg = compose(overrides)
    except Exception:  # noqa: BLE001  (a sweep's `a,b` values, or an error Hydra reports once it composes)
        try:  # then the folders alone
            cfg = compose([o for o in overrides if o.split("=", 1)[0].lstrip("+~").split(".", 1)[0] == "paths"])
        except Exception:  # noqa: BLE001
            return None
        if any(a in ("-m", "--multirun") for a in argv):
            settings.append("paths.cache_dir")  # a sweep's jobs nearly all train stages
    else:
        try:
            plan = Plan.from_config(cfg, overrides)
            if plan.stage_parts or plan.is_stage:
                settings.append("paths.cache_dir")
        except Exception:  # noqa: BLE001  (no choices yet, or a recipe validate will reject)
            pass
    try:
        check_writable(cfg, settings)
    except ConfigError as err:
        return str(err)
    except Exception:  # noqa: BLE001  (a path that does not resolve: Hydra says which)
        return None
    return None


def _write_error(cfg: DictConfig, err: OSError) -> str | None:
    """One line for a write into the output or cache folder that failed at run time: the folder and the setting
    that moves it (None for a path elsewhere, e.g. a dataset file: its traceback says more)."""
    if err.errno not in _NOT_WRITABLE or not err.filename:
        return None
    target = Path(err.filename).absolute()
    for setting in PATH_SETTINGS:
        folder = OmegaConf.select(cfg, setting, default=None)
        if folder and target.is_relative_to(Path(folder).absolute()):
            why = f"{(err.strerror or type(err).__name__).lower()} on {target}"
            return folder_message(setting, target.parent, why)
    return None


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def cli(cfg: DictConfig) -> None:
    from ulrzoo.train.run import main  # heavy imports after the config is known to be usable

    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)
    try:
        check_overrides(cfg, overrides)  # a typo'd `+pipline=` is named as such, before "missing choice"
        check_choices(cfg)
        main(cfg, overrides, hc.runtime.output_dir)
    except (ConfigError, NonFiniteLossError) as err:
        kind = "config error" if isinstance(err, ConfigError) else "training stopped"
        print(f"{kind}: {err}", file=sys.stderr)
        if hc.mode == RunMode.MULTIRUN:
            raise  # the launcher records this job as failed; exiting here would end the whole sweep
        sys.exit(2 if isinstance(err, ConfigError) else 1)
    except OSError as err:
        message = _write_error(cfg, err)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        if hc.mode == RunMode.MULTIRUN:
            raise
        sys.exit(1)


def main(argv: list[str] | None = None) -> int:
    """The `train` subcommand: Hydra reads its overrides from sys.argv, so argv becomes sys.argv[1:] first."""
    argv = list(sys.argv[1:] if argv is None else argv)
    register_plugins()
    problem = preflight(argv)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 1
    saved = sys.argv
    sys.argv = [saved[0], *argv]
    try:
        cli()
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
