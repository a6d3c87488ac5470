"""The config tree (`conf/`), its resolvers, and composing a config outside the CLI.

Resolvers: ``ulrzoo_div`` (integer division that must be exact), ``ulrzoo_tag`` (the run-folder suffix),
``ulrzoo_if``, ``ulrzoo_for_seg`` (a value that may differ per backbone), ``ulrzoo_by_scale`` (per scale),
``ulrzoo_weight`` (a pretrained file's local path, see ulrzoo.weights) and ``ulrzoo_weight_key``. The run-folder
name (``hydra.run.dir``) is built by ``ulrzoo_tag`` from the task overrides, keeping the ones
``ulrzoo.config.identity.in_folder_name`` keeps.

``compose`` turns Hydra's composition errors (an unknown group option, a key that is not in the config, an
override that does not parse) into one ConfigError naming the override and what is allowed.
"""

from __future__ import annotations

import difflib
import hashlib
import re
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.identity import in_folder_name
from ulrzoo.core.errors import ConfigError
from ulrzoo.weights.lookup import resolve_weight_path

_PACKAGE = Path(__file__).resolve().parents[1]
CONF_DIR = _PACKAGE / "conf"   # package data: a wheel install composes the same tree as a checkout


def project_file(relative: str) -> Path:
    """A file of the project's top level (``sweeps/``, ``baselines/zoo.yaml``): the checkout's own when the package
    runs from one (an editable install, the tests), else the copy the wheel ships (``ulrzoo/_project/``, setup.py)."""
    checkout = _PACKAGE.parent / relative
    return checkout if checkout.exists() else _PACKAGE / "_project" / relative


SWEEPS_DIR = project_file("sweeps")   # the sweeps search path (hydra_plugins): sweeps/sweep/<name>.yaml


def default_output_dir() -> Path:
    """A run's ``paths.output_dir`` with no override ($ULRZOO_OUTPUT, else ``outputs``: conf/paths/default.yaml),
    for the commands that are not runs (report, attack) to put their default outputs beside the runs'."""
    paths = OmegaConf.load(CONF_DIR / "paths" / "default.yaml")
    return Path(str(OmegaConf.select(paths, "output_dir")) or "outputs")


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


def is_per_backbone(value) -> bool:
    """A per-backbone value: a mapping from backbone names (conf/seg/) and `default` to values."""
    return isinstance(value, DictConfig) and "default" in value and set(value) <= {"default", *choices("seg")}


def _entry(table, name: str, what: str):
    """The entry ``name`` of a per-backbone / per-scale ``table`` (``default`` for a name it lacks), or ``table``
    itself when it is a plain value."""
    if not isinstance(table, (dict, DictConfig)):   # a literal {..} arrives as a dict, a ${node} as a DictConfig
        return table
    if name in table:
        return table[name]
    if "default" in table:
        return table["default"]
    raise ConfigError(f"the per-{what} value {dict(table)} has no entry for {what.replace('backbone', 'seg')}={name} "
                      f"and no `default`: add `{name}: ...` or `default: ...` to it")


def _for_seg(value, seg_name):
    """`${ulrzoo_for_seg:VALUE,SEG}`: VALUE itself, or, when VALUE is a per-backbone mapping such as
    `{default: 40, sam: 80}`, its entry for the backbone SEG (`default` for one it does not name)."""
    return _entry(value, str(seg_name), "backbone")


def _by_scale(table, *, _root_):
    """`${ulrzoo_by_scale:{paper: 101, default: 18}}`: the entry of a per-scale table for the run's scale
    (`scale.name`; `default` for a scale it does not name). It lets a backbone keep its sizes in its own
    conf/seg/ file instead of one entry per conf/scale/ file."""
    return _entry(table, str(OmegaConf.select(_root_, "scale.name", default="default")), "scale")


def _weight(key, *, _root_):
    """`${ulrzoo_weight:KEY}`: the local path of a pretrained file (see ulrzoo.weights)."""
    return resolve_weight_path(key, _root_)


def _weight_key(key):
    """`${ulrzoo_weight_key:KEY}`: KEY itself (ulrzoo.weights uses it to read which file a config asks for)."""
    return key


def register_resolver(name: str, fn) -> None:
    if not OmegaConf.has_resolver(name):
        OmegaConf.register_new_resolver(name, fn)


for _name, _fn in (("ulrzoo_div", _div), ("ulrzoo_tag", _tag), ("ulrzoo_if", _if), ("ulrzoo_for_seg", _for_seg),
                   ("ulrzoo_by_scale", _by_scale), ("ulrzoo_weight", _weight), ("ulrzoo_weight_key", _weight_key)):
    register_resolver(_name, _fn)


def choices(group: str) -> list[str]:
    """The options of a config group, from the files in conf/<group>/ (and sweeps/<group>/)."""
    return sorted({p.stem for d in (CONF_DIR, SWEEPS_DIR) for p in (d / group).glob("*.yaml")})


def is_group(key: str) -> bool:
    """Whether an override key names a config group (`pipeline`, `seg`, `sweep`, `hydra/launcher`, `seg@x`)
    rather than a value: `+group=option` appends a choice, which is legitimate."""
    key = key.lstrip("+~").split("@", 1)[0]
    return "/" in key or ("." not in key and any((d / key).is_dir() for d in (CONF_DIR, SWEEPS_DIR)))


def config_keys(cfg: DictConfig) -> list[str]:
    """Every dotted key of a composed config (values unresolved: a missing or broken one is still a key)."""
    out: list[str] = []

    def walk(node, prefix: str) -> None:
        for key, value in node.items():
            path = f"{prefix}{key}"
            out.append(path)
            if isinstance(value, dict):
                walk(value, path + ".")

    walk(OmegaConf.to_container(cfg, resolve=False, throw_on_missing=False), "")
    return out


def nearest_keys(key: str, keys: list[str], n: int = 3) -> list[str]:
    """The keys most like `key` (difflib), whole dotted paths first, then by the last part alone."""
    near = difflib.get_close_matches(key, keys, n=n, cutoff=0.6)
    if len(near) < n:  # `+scale.batchsize` ~ `scale.batch_size`, `+epoch` ~ `scale.epochs`: compare leaves too
        by_leaf: dict[str, list[str]] = {}
        for k in keys:
            by_leaf.setdefault(k.rsplit(".", 1)[-1], []).append(k)
        for leaf in difflib.get_close_matches(key.rsplit(".", 1)[-1], list(by_leaf), n=n, cutoff=0.7):
            near += [k for k in by_leaf[leaf] if k not in near]
    return near[:n]


def _group_overrides(overrides) -> list[str]:
    return [str(o) for o in overrides if "=" in str(o) and is_group(str(o).split("=", 1)[0])]


def _hydra_error(err: Exception, overrides: list[str]) -> ConfigError | None:
    """Hydra's composition error -> one ConfigError naming the override and what is allowed (None: not one of them)."""
    from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException

    if isinstance(err, MissingConfigException) and err.missing_cfg_file:
        group, _, option = err.missing_cfg_file.rpartition("/")
        given = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") == group]
        what = given[-1] if given else f"{group}={option}"
        allowed = ", ".join(err.options) if err.options else ", ".join(choices(group)) or "none"
        return ConfigError(f"{what}: there is no config '{err.missing_cfg_file}'; the choices of {group} are: {allowed}")
    if isinstance(err, OverrideParseException):
        return ConfigError(f"{err.override}: the override does not parse: {err.message.splitlines()[0]} "
                           "(see https://hydra.cc/docs/advanced/override_grammar/basic)")
    if isinstance(err, ConfigCompositionException):
        message = str(err)
        found = re.match(r"Could not override '([^']+)'", message)
        if found:  # a key that is not in the config: name the nearest ones, not Hydra's "use +key" advice
            key = found.group(1)
            try:
                keys = config_keys(_compose(_group_overrides(overrides)))
            except Exception:  # noqa: BLE001  (best effort: the error itself comes next)
                keys = []
            near = nearest_keys(key, keys)
            return ConfigError(f"{key}: not a key of the config"
                               + (f"; nearest: {', '.join(near)}" if near else "; list the keys with: "
                                  "python -m ulrzoo +pipeline=P +seg=S --cfg job"))
        return ConfigError(message or type(err).__name__)
    return None


def _compose(overrides: list[str]) -> DictConfig:
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return hydra_compose(config_name="config", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=list(overrides))


def compose(overrides: list[str]) -> DictConfig:
    """Compose `conf/config.yaml` with CLI-style overrides, inside or outside a Hydra app.

    Raises ConfigError for an unknown group option (listing the group's choices), a key that is not in
    the config (listing the nearest keys) or an override that does not parse."""
    from hydra.errors import HydraException

    overrides = [str(o) for o in overrides]
    try:
        return _compose(overrides)
    except (HydraException, OSError) as err:  # MissingConfigException is an OSError too
        converted = _hydra_error(err, overrides)
        if converted is None:
            raise
        raise converted from None
