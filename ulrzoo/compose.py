"""The config tree (`conf/`), its resolvers, and composing a config outside the CLI.

Resolvers: ``ulrzoo_div`` (integer division that must be exact), ``ulrzoo_tag`` (the run-folder suffix),
``ulrzoo_if``, ``ulrzoo_weight`` (a pretrained file's local path, see ulrzoo.weights) and
``ulrzoo_weight_key``. The run-folder name (``hydra.run.dir``) is built by ``ulrzoo_tag`` from the task
overrides, keeping the ones ``ulrzoo.identity.in_folder_name`` keeps.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ulrzoo.errors import ConfigError
from ulrzoo.identity import in_folder_name
from ulrzoo.weights.lookup import resolve_weight_path

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def _div(a, b) -> int:
    a, b = int(a), int(b)
    if b <= 0 or a % b:
        raise ConfigError(f"{a} is not a multiple of {b} (scale.hr must be a multiple of scale.sr_in)")
    return a // b


def _tag(overrides) -> str:
    """Run-folder suffix for the overrides that change a run (empty when there are none).

    ``overrides``: the task overrides (a list: kept where ``identity.in_folder_name`` says so, sorted and
    ","-joined as Hydra's override_dirname is), or an already filtered, joined string (the sweeps' job extra).
    """
    if isinstance(overrides, str):
        override_dirname = overrides
    else:
        override_dirname = ",".join(sorted(o for o in map(str, overrides or []) if in_folder_name(o)))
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
    return resolve_weight_path(key, _root_)


def _weight_key(key):
    """`${ulrzoo_weight_key:KEY}`: KEY itself (ulrzoo.weights uses it to read which file a config asks for)."""
    return key


def register_resolver(name: str, fn) -> None:
    if not OmegaConf.has_resolver(name):
        OmegaConf.register_new_resolver(name, fn)


for _name, _fn in (("ulrzoo_div", _div), ("ulrzoo_tag", _tag), ("ulrzoo_if", _if), ("ulrzoo_weight", _weight),
                   ("ulrzoo_weight_key", _weight_key)):
    register_resolver(_name, _fn)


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
