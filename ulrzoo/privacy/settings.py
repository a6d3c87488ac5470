"""The privacy commands' settings: Hydra config under ``conf/privacy/`` (``ulrzoo privacy``) and ``conf/attack/``
(``ulrzoo attack train``), composed from the command line's ``key=value`` arguments.

Each command's folder is its own config root: ``data=privacy_folder`` / ``scale=paper`` choose a group option,
``data.num=8`` / ``evaluator.vlm.timeout=3`` override a value. An unknown key is refused naming the nearest
keys, an unknown option naming the choices. On top of Hydra's grammar the documented command lines keep their
forms: ``key=a,b`` for a key whose default is a list (a list, not a sweep), repeatable keys (``ckpt=A ckpt=B``)
collecting a list, and aliases (``evaluator=ocr,face`` for ``evaluators=[ocr,face]``). Evaluator settings are
discovered: every ``conf/privacy/evaluator/<name>.yaml`` is composed at ``evaluator.<name>``.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from ulrzoo.config.compose import CONF_DIR, config_keys, nearest_keys
from ulrzoo.core.errors import ConfigError

PRIVACY_CONF = CONF_DIR / "privacy"
ATTACK_CONF = CONF_DIR / "attack"


@dataclass(eq=False)   # hashed by identity: defaults() caches per command
class Command:
    """How a command's ``key=value`` arguments become a config."""

    root: Path                          # its config folder
    config_name: str                    # its primary config there
    prog: str                           # for messages: "ulrzoo privacy"
    repeatable: tuple[str, ...] = ()    # key=a key=b -> [a, b]
    aliases: Mapping[str, str] = field(default_factory=dict)   # command-line key -> config key
    discovered: Mapping[str, str] = field(default_factory=dict)  # group folder -> package: every option at package.<name>

    def groups(self) -> list[str]:
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and p.name not in self.discovered)

    def options(self, group: str) -> list[str]:
        return sorted(p.stem for p in (self.root / group).glob("*.yaml"))

    def discovered_overrides(self) -> list[str]:
        return [f"+{group}@{package}.{name}={name}" for group, package in self.discovered.items()
                for name in self.options(group)]


PRIVACY = Command(PRIVACY_CONF, "privacy", "ulrzoo privacy", repeatable=("ckpt", "attack"),
                  aliases={"evaluator": "evaluators"}, discovered={"evaluator": "evaluator"})
ATTACK = Command(ATTACK_CONF, "train", "ulrzoo attack train")


def _hydra_compose(command: Command, overrides: list[str]) -> DictConfig:
    """Compose ``command``'s primary config (its folder as the config root; an already initialised Hydra, such as
    a test's or an app's, is set aside and put back)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    gh = GlobalHydra.instance()
    saved = gh.hydra if gh.is_initialized() else None
    if saved is not None:
        gh.clear()
    try:
        with initialize_config_dir(config_dir=str(command.root), version_base="1.3"):
            return compose(config_name=command.config_name, overrides=overrides, return_hydra_config=True)
    finally:
        if saved is not None:
            GlobalHydra.instance().initialize(saved)


def _quoted(value: str) -> str:
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _parses(override: str) -> bool:
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        return not OverridesParser.create().parse_override(override).is_sweep_override()
    except HydraException:
        return False


def _choices(cfg: DictConfig) -> dict[str, str]:
    return {k: v for k, v in OmegaConf.to_container(cfg.hydra.runtime.choices).items() if not str(k).startswith("hydra")}


def _plain(cfg: DictConfig) -> dict:
    return {k: OmegaConf.to_container(v, resolve=True) if isinstance(v, (DictConfig, ListConfig)) else v
            for k, v in cfg.items() if k != "hydra"}


def defaults(command: Command) -> tuple[dict, dict[str, str]]:
    """The command's settings with no argument, and the group choices they were composed with (a fresh copy)."""
    return copy.deepcopy(_defaults(command))


@functools.cache
def _defaults(command: Command) -> tuple[dict, dict[str, str]]:
    cfg = _hydra_compose(command, command.discovered_overrides())
    return _plain(cfg), _choices(cfg)


def _keys(settings: dict) -> list[str]:
    return [k for k in config_keys(OmegaConf.create(settings)) if not k.rsplit(".", 1)[-1].startswith("_")]


def _value_at(settings: dict, key: str):
    node = settings
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(key)
        node = node[part]
    return node


def compose_args(command: Command, argv: Sequence[str]) -> tuple[dict, dict[str, str]]:
    """``key=value`` arguments -> (settings, group choices). Raises ConfigError naming the argument."""
    base, _ = defaults(command)
    keys = _keys(base)
    groups = command.groups()
    overrides, repeated = [], {k: [] for k in command.repeatable}
    for token in argv:
        key, eq, value = str(token).partition("=")
        if not eq or not key:
            raise ConfigError(f"argument {token!r}: expected key=value (see {command.prog} --help)")
        key = command.aliases.get(key, key)
        if key in repeated:
            repeated[key].append(value)
            continue
        if key in groups:
            options = command.options(key)
            if value not in options:
                raise ConfigError(f"{token}: expected one of {', '.join(options)}")
            overrides.append(f"{key}={value}")
            continue
        try:
            default = _value_at(base, key)
        except KeyError:
            default = None
            if not any(key.startswith(f"{g}.") for g in groups):   # a group's keys depend on its option: Hydra decides
                near = nearest_keys(key, keys + groups)
                raise ConfigError(f"{token}: {key} is not a setting of {command.prog}"
                                  + (f"; nearest: {', '.join(near)}" if near else "")
                                  + f" (list them with: {command.prog} --help)") from None
        if isinstance(default, list) and not value.startswith("["):
            value = "[" + ",".join(_quoted(v) if not _parses(f"x={v}") else v for v in value.split(",") if v) + "]"
        elif not _parses(f"{key}={value}"):
            value = _quoted(value)
        overrides.append(f"{key}={value}")
    try:
        cfg = _hydra_compose(command, command.discovered_overrides() + overrides)
    except Exception as err:   # noqa: BLE001  (Hydra's composition errors, made into one line naming the key)
        chosen = [o for o in overrides if o.split("=", 1)[0] in groups]
        raise _composition_error(err, command, chosen) from None
    settings, choices = _plain(cfg), _choices(cfg)
    for key, values in repeated.items():
        settings[key] = list(values)
    return settings, choices


def _composition_error(err: Exception, command: Command, chosen: list[str]) -> Exception:
    """Hydra's error -> one ConfigError; a key the chosen group options do not have names the nearest they do."""
    import re

    from hydra.errors import HydraException

    if not isinstance(err, (HydraException, OSError)):
        return err
    message = str(err).splitlines()[0] if str(err) else type(err).__name__
    found = re.match(r"Could not override '([^']+)'", message)
    if found:
        key = found.group(1)
        try:
            keys = _keys(_plain(_hydra_compose(command, command.discovered_overrides() + chosen)))
        except Exception:  # noqa: BLE001  (best effort: the error itself comes next)
            keys = []
        near = nearest_keys(key, [k for k in keys if k != key])
        return ConfigError(f"{key}: not a setting of {command.prog}" + (f" with {' '.join(chosen)}" if chosen else "")
                           + (f"; nearest: {', '.join(near)}" if near else ""))
    return ConfigError(f"{command.prog}: {message}")


def help_text(command: Command) -> str:
    """The settings and their defaults, one ``key=default`` a line (lists comma-joined, as typed)."""
    settings, choices = defaults(command)
    lines = [f"Settings ({command.prog} key=value; defaults shown):"]
    for group in command.groups():
        lines.append(f"  {group}={choices.get(group)}   (choices: {', '.join(command.options(group))})")
    for key in _keys(settings):
        value = _value_at(settings, key)
        if isinstance(value, dict):
            continue
        shown = ",".join(map(str, value)) if isinstance(value, list) else "null" if value is None else value
        alias = next((a for a, k in command.aliases.items() if k == key), key)
        lines.append(f"  {alias}={shown}" + ("   (repeatable)" if key in command.repeatable else ""))
    for group in command.groups():
        for option in command.options(group):
            if option != choices.get(group):
                lines.append(f"  with {group}={option}: " + "  ".join(_option_lines(command.root, group, option)))
    return "\n".join(lines)


def _option_lines(root: Path, group: str, option: str) -> list[str]:
    file = root / group / f"{option}.yaml"
    glob = "@package _global_" in file.read_text().split("\n", 1)[0]
    values = OmegaConf.to_container(OmegaConf.load(file))
    return [f"{'' if glob else group + '.'}{k}={'null' if v is None else v}" for k, v in values.items()
            if k != "defaults"]


def as_list(value) -> list:
    return list(value) if isinstance(value, (list, tuple, ListConfig)) else [value]
