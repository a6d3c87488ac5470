"""`ulrzoo train +pipeline=P +seg=S [overrides]` (or `ulrzoo +pipeline=P ...`, `python -m ulrzoo ...`): train (if the
recipe trains) and test one pipeline. Hydra composes ulrzoo/conf; `--help` shows its config groups.

Bad input ends in one line on stderr, before anything trains: a config error (exit 2), or a folder the run
cannot write, named with the setting that moves it (exit 1). A run that ends in a config error leaves no run
folder behind (Hydra makes it before the task starts: it is removed again while it holds only Hydra's files).
"""

from __future__ import annotations

import errno
import shutil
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


def preflight(argv: list[str]) -> tuple[str, int] | None:
    """(the one-line error, the exit status) of a command that must not reach Hydra, or None.

    Runs before Hydra: a single run whose overrides do not compose (an unknown `+pipeline=`, a key that is
    not in the config) is a config error (2) in one line, not Hydra's multi-line report with exit 1; and
    Hydra makes the run folder under paths.output_dir before the task starts, so a read-only output or
    cache folder (1) would otherwise end in Hydra's PermissionError traceback. What this check cannot
    compose in a sweep (its `a,b` values) or with Hydra's other flags is left to Hydra and validate.
    """
    if any(a.startswith("-") and a not in _PLAIN_FLAGS for a in argv):
        return None
    overrides = [a for a in argv if not a.startswith("-") and not a.lstrip("+~").startswith("hydra")]
    multirun = any(a in ("-m", "--multirun") for a in argv)
    settings = ["paths.output_dir"]
    try:
        cfg = compose(overrides)
    except Exception as err:  # noqa: BLE001  (a sweep's `a,b` values, or an error Hydra reports once it composes)
        if isinstance(err, ConfigError) and not multirun:
            return f"config error: {str(err).splitlines()[0]}", 2
        try:  # then the folders alone
            cfg = compose([o for o in overrides if o.split("=", 1)[0].lstrip("+~").split(".", 1)[0] == "paths"])
        except Exception:  # noqa: BLE001
            return None
        if multirun:
            settings.append("paths.cache_dir")  # a sweep's jobs nearly all train stages
    else:
        try:
            plan = Plan.from_config(cfg, overrides)
            if plan.stage_parts or plan.is_stage:
                settings.append("paths.cache_dir")
        except Exception:  # noqa: BLE001  (no choices yet, or a recipe validate will reject)
            pass
    try:
        folder = Path(OmegaConf.select(cfg, "paths.output_dir")).absolute()
        _ROOT_EXISTED[folder] = folder.exists()   # a root this command creates goes again with its run folder
    except Exception:  # noqa: BLE001  (Hydra reports a path that does not resolve)
        pass
    try:
        check_writable(cfg, settings)
    except ConfigError as err:
        return f"error: {err}", 1
    except Exception:  # noqa: BLE001  (a path that does not resolve: Hydra says which)
        return None
    return None


_ROOT_EXISTED: dict[Path, bool] = {}   # paths.output_dir -> whether it existed before this command (preflight)
_HYDRA_ONLY = {".hydra"}   # what Hydra puts in a run folder before the task starts (and the job's log)


def remove_unused_run_folder(run_dir: Path, output_dir: str | Path | None) -> bool:
    """Remove a run folder that holds only what Hydra made before the task (``.hydra/``, the job's ``*.log``),
    then its parents that are left empty, up to the output folder (kept unless this command created it);
    returns whether it removed the run folder.

    A config error stops the run before it writes anything, and an empty folder per typo would look like a
    run that crashed. A folder with anything else in it (a checkpoint, results.json) is never touched.
    """
    run_dir = Path(run_dir)
    try:
        entries = list(run_dir.iterdir())
    except OSError:
        return False
    if any(not (e.name in _HYDRA_ONLY or (e.is_file() and e.suffix == ".log")) for e in entries):
        return False
    shutil.rmtree(run_dir, ignore_errors=True)
    if output_dir is None:
        return not run_dir.exists()
    root = Path(output_dir).absolute()
    parent = run_dir.absolute().parent
    while parent != root and parent.is_relative_to(root):
        try:
            parent.rmdir()   # only when empty: a sibling run keeps its parents
        except OSError:
            break
        parent = parent.parent
    if parent == root and _ROOT_EXISTED.get(root) is False:
        try:
            root.rmdir()
        except OSError:
            pass
    return not run_dir.exists()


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


def _output_dir(cfg: DictConfig) -> str | None:
    try:
        return OmegaConf.select(cfg, "paths.output_dir", default=None)
    except Exception:  # noqa: BLE001  (an interpolation that does not resolve: keep every parent)
        return None


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def cli(cfg: DictConfig) -> dict:
    """One run; returns its results (Hydra keeps them as the job's return value: a sweep reads its folder,
    ``run.dir``, from them, see ulrzoo.train.sweeper.job_folder)."""
    from ulrzoo.train.run import main  # heavy imports after the config is known to be usable

    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)
    try:
        check_overrides(cfg, overrides)  # a typo'd `+pipline=` is named as such, before "missing choice"
        check_choices(cfg)
        return main(cfg, overrides, hc.runtime.output_dir)
    except (ConfigError, NonFiniteLossError) as err:
        kind = "config error" if isinstance(err, ConfigError) else "training stopped"
        print(f"{kind}: {err}", file=sys.stderr)
        if isinstance(err, ConfigError):
            remove_unused_run_folder(Path(hc.runtime.output_dir), _output_dir(cfg))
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
        message, status = problem
        print(message, file=sys.stderr)
        return status
    saved = sys.argv
    sys.argv = [saved[0], *argv]
    try:
        cli()
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
