"""The navigation settings: the config group ``nav`` of the package's Hydra tree (conf/nav/default.yaml),
composed with Hydra's compose API and checked.

``load_nav_config(["algorithm.max_steps=300", "world.rooms=[1,1]"])`` composes ``nav/default`` from
``ulrzoo.config.compose.CONF_DIR`` with those overrides (Hydra's override grammar, as a run's). Refused, with
one ConfigError each: a key that is not a setting (naming the nearest ones, as ``check_overrides`` does for
runs), an appended ``+key`` unless it is an argument of the engine's class, a removed ``~key``, an override that
does not parse, and any value of the wrong type or range (every bad value listed). :func:`settings_help` is the
list ``ulrzoo nav --help`` prints.
"""

from __future__ import annotations

import importlib
import inspect
import re

from omegaconf import DictConfig, ListConfig, OmegaConf

from ulrzoo.config.compose import CONF_DIR, config_keys, nearest_keys
from ulrzoo.config.validation import BOOLEAN, Rule, integer, number, shown
from ulrzoo.core.errors import ConfigError
from ulrzoo.data.classes import CLASS_NAMES

NAV_CONFIG_NAME = "nav/default"
NAV_CONFIG = CONF_DIR / "nav" / "default.yaml"
ENGINE_METHODS = ("render", "depth_mm", "ray", "collides", "close")
STARTS = ("corridor", "room")
RECOVERY = ("new_place", "every_move")   # when a full recovery turn is made (algorithm.recovery)


def _is_list(v, n: int | None = None) -> bool:
    return isinstance(v, ListConfig | list) and (n is None or len(v) == n)


def _range(item: Rule) -> Rule:
    return Rule(lambda v: _is_list(v, 2) and all(item.test(x) for x in v) and v[0] <= v[1],
                f"[min, max] with min <= max, each {item.allowed}")


def _subset(allowed: tuple[str, ...], what: str) -> Rule:
    return Rule(lambda v: _is_list(v) and len(v) > 0 and all(isinstance(x, str) and x in allowed for x in v),
                f"a non-empty list of {what} ({', '.join(allowed)})")


_POSITIVE = number(0.0, low_open=True)
_ANGLE = number(0.0, 180.0, low_open=True, high_open=True)
# Every setting's type and range (the world's rules: what build_world accepts, conf/nav/default.yaml says why).
NAV_RULES: tuple[tuple[str, Rule], ...] = (
    ("algorithm.recovery_frames", integer(1)), ("algorithm.align_step_deg", number(0.0, 360.0, low_open=True)),
    ("algorithm.align_tolerance", number(0.0, 1.0)), ("algorithm.approach_m", _POSITIVE),
    ("algorithm.stop_fraction", number(0.0, 1.0, low_open=True)), ("algorithm.confirm_found", BOOLEAN),
    ("algorithm.min_target_pixels", number(0.0, 1.0)),
    ("algorithm.waypoint_interval_px", _POSITIVE), ("algorithm.branch_px", _POSITIVE),
    ("algorithm.reference_size", integer(1)), ("algorithm.floor_move_m", _POSITIVE),
    ("algorithm.max_floor_moves", integer(1)), ("algorithm.explore_m", _POSITIVE), ("algorithm.novelty_m", number(0.0)),
    ("algorithm.max_waypoint_turn_deg", number(0.0, 180.0)), ("algorithm.map_range_m", _POSITIVE),
    ("algorithm.min_opening_m", number(0.0)), ("algorithm.max_attempts", integer(1)), ("algorithm.max_replans", integer(0)),
    ("algorithm.recovery", Rule(lambda v: v in RECOVERY, f"one of {', '.join(RECOVERY)}")),
    ("algorithm.stale_bumps", integer(1)), ("algorithm.reposition_m", _POSITIVE),
    ("algorithm.branch_bonus_m", number(0.0)), ("algorithm.hfov_deg", _ANGLE), ("algorithm.max_steps", integer(1)),
    ("algorithm.max_align_rotations", integer(1)), ("algorithm.max_bumps", integer(0)),
    ("algorithm.sidestep_deg", number(-360.0, 360.0)), ("algorithm.sidestep_m", number(0.0)),
    ("robot.radius", _POSITIVE), ("robot.camera_height", _POSITIVE), ("robot.camera_pitch_deg", number(-90.0, 90.0)),
    ("robot.fovy_deg", _ANGLE), ("robot.collision_step_m", _POSITIVE),
    ("world.rooms", _range(integer(1))), ("world.corridor_width", number(1.0)), ("world.room_width", _range(_POSITIVE)),
    ("world.room_depth", _range(_POSITIVE)), ("world.door_width", number(0.7)), ("world.wall_height", _POSITIVE),
    ("world.extra_furniture", _range(integer(0))),
    ("render.size", integer(16, null=True)), ("render.oracle_size", integer(16)),
    ("protocol.targets", _subset(tuple(CLASS_NAMES[1:]), "class names")),
    ("protocol.starts", _subset(STARTS, "start kinds")),
    ("protocol.repeats", integer(1)), ("protocol.world_seed", integer(0, 2**32 - 1)), ("protocol.houses", integer(1)),
    ("model.backend", Rule(lambda v: v in ("eager", "onnx", "torchscript", "pt2"), "one of eager, onnx, torchscript, pt2")),
    ("model.precision", Rule(lambda v: v in ("fp32", "bf16", "int8"), "one of fp32, bf16, int8")),
    ("noise.rotation_deg", number(0.0, 45.0)), ("noise.forward_frac", number(0.0, 0.5)), ("noise.oracle", BOOLEAN),
    ("paths.output_dir", Rule(lambda v: isinstance(v, str) and bool(v.strip()), "a folder (a non-empty path)")),
)
# The settings that make an episode what it is (with the model file and the trial): an episode file is reused only
# when they match. protocol.targets/starts/repeats only choose which trials run; paths.output_dir is where they go.
EPISODE_SETTINGS = ("engine", "algorithm", "robot", "world", "noise", "model", "protocol.world_seed")


# ---- composing -------------------------------------------------------------------------------------------

def _compose(overrides: list[str]) -> DictConfig:
    """Compose ``nav/default`` from the package's tree (an initialised Hydra, such as a run's app rendering
    data=simworld or a test's, is set aside and put back)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    gh = GlobalHydra.instance()
    saved = gh.hydra if gh.is_initialized() else None
    if saved is not None:
        gh.clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name=NAV_CONFIG_NAME, overrides=overrides)
    finally:
        if saved is not None:
            GlobalHydra.instance().initialize(saved)


def _keys() -> list[str]:
    """Every setting (dotted leaf key) of the defaults."""
    keys = config_keys(_compose([]))
    return [k for k in keys if not any(o.startswith(k + ".") for o in keys)]


def locate(path: str):
    """The object of a dotted path (``module.Class``), as Hydra's ``_target_`` is resolved; ImportError or
    AttributeError naming what is missing."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        module = ".".join(parts[:i])
        try:
            obj = importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name is None or not (module + ".").startswith(err.name + "."):
                raise   # the module is there, a dependency of it is not
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(f"no module named {parts[0]!r}")


def _split(override: str) -> tuple[str, str, str]:
    """(prefix of +, ++ or ~, key, value) of an override."""
    key, _, value = override.partition("=")
    prefix = re.match(r"^(\+\+|\+|~)?", key).group(0)
    return prefix, key[len(prefix):], value


def _unknown(override: str, key: str, keys: list[str]) -> str:
    near = nearest_keys(key, keys)
    hint = f"; an argument of the engine's class is appended: +{key}=..." if key.startswith("engine.") else ""
    return (f"bad override {override}: {key} is not a navigation setting"
            + (f"; nearest: {', '.join(near)}" if near else "") + hint + " (the settings: ulrzoo nav --help)")


def _lists(overrides: list[str]) -> list[str]:
    """``protocol.targets=chair,sofa`` (a key whose default is a list) as ``protocol.targets=[chair,sofa]``: Hydra
    would read the commas as a sweep, which a navigation command does not run."""
    bare = [o for o in overrides if not _split(o)[0] and "," in o.partition("=")[2] and not o.partition("=")[2].startswith("[")]
    if not bare:
        return overrides
    defaults = _compose([])
    listed = {k for k in _keys() if isinstance(OmegaConf.select(defaults, k), ListConfig)}
    return [f"{o.partition('=')[0]}=[{o.partition('=')[2]}]" if o in bare and o.partition("=")[0] in listed else o
            for o in overrides]


def _engine_arguments(cfg: DictConfig) -> tuple[bool, list[str]]:
    """(whether the engine's class takes any keyword, its keyword parameters) for ``+engine.X`` overrides."""
    try:
        params = inspect.signature(locate(str(cfg.engine._target_))).parameters
    except Exception:  # noqa: BLE001  (the engine check below names the problem)
        return False, []
    names = [n for n, p in params.items() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and n not in ("world", "camera")]
    return any(p.kind is p.VAR_KEYWORD for p in params.values()), names


def _check_overrides(overrides: list[str], cfg: DictConfig | None) -> None:
    """``~key`` and ``+key`` (an appended key nothing would read) refused; ``+engine.X`` only for the engine's own
    arguments. ``cfg``: the composed settings (None when composing failed: the keys of the defaults are used)."""
    lines, keys = [], None
    for o in overrides:
        prefix, key, _ = _split(o)
        if not prefix:
            continue
        keys = keys or _keys()
        if prefix == "~":
            lines.append(f"bad override {o}: a navigation setting cannot be removed; set it (e.g. {key}=null) instead")
        elif prefix == "++" and key in keys:
            continue
        elif key.startswith("engine.") and key.count(".") == 1:
            if cfg is None:
                continue   # composing failed for another override: that one is named
            takes_any, names = _engine_arguments(cfg)
            if not (takes_any or key.split(".", 1)[1] in names):
                near = nearest_keys(key, [f"engine.{n}" for n in names] + keys)
                lines.append(f"bad override {o}: {cfg.engine._target_} takes no argument {key.split('.', 1)[1]!r}"
                             + (f"; nearest: {', '.join(near)}" if near else ""))
        elif key in keys:
            lines.append(f"bad override {o}: {key} is a setting already: set it without the '+' ({key}=...)")
        else:
            lines.append(_unknown(o, key, keys))
    if lines:
        raise ConfigError("nav: " + "\nnav: ".join(lines))


def check_nav_config(cfg: DictConfig) -> None:
    """Every setting of NAV_RULES has a value of the right type and range, and the engine names a class with the
    Engine protocol's methods; one ConfigError lists every bad one."""
    bad = []
    for key, rule in NAV_RULES:
        value = OmegaConf.select(cfg, key, default="<missing>", throw_on_missing=False)
        if not rule.test(value):
            bad.append(f"{key}={shown(value, compact=True)}: must be {rule.allowed}")
    engine = cfg.get("engine")
    if not isinstance(engine, DictConfig) or not isinstance(engine.get("_target_"), str):
        bad.append(f"engine={shown(engine, compact=True)}: must be a node with a _target_ (the engine's class), e.g. "
                   "engine._target_=ulrzoo.nav.mujoco_engine.MujocoEngine")
    else:
        try:
            cls = locate(engine._target_)
        except (ImportError, AttributeError) as err:
            bad.append(f"engine._target_={engine._target_}: cannot be imported ({err})")
        else:
            missing = [m for m in ENGINE_METHODS if not callable(getattr(cls, m, None))]
            if missing:
                bad.append(f"engine._target_={engine._target_}: not an ulrzoo.nav.engine.Engine (no {', '.join(missing)})")
    if bad:
        raise ConfigError("nav: " + bad[0] if len(bad) == 1 else
                          "\n".join([f"nav: {len(bad)} invalid settings:", *("  " + b for b in bad)]))


def load_nav_config(overrides: list[str] | None = None) -> DictConfig:
    """The navigation settings (conf/nav/default.yaml, composed with Hydra) with ``overrides`` such as
    ``algorithm.max_steps=300`` applied and checked (ConfigError: unknown key with the nearest ones, bad value)."""
    from hydra.errors import ConfigCompositionException, HydraException, OverrideParseException

    overrides = _lists([str(o) for o in overrides or []])
    try:
        cfg = _compose(overrides)
    except OverrideParseException as err:
        raise ConfigError(f"nav: bad override {err.override}: it does not parse: {err.message.splitlines()[0]} "
                          "(see https://hydra.cc/docs/advanced/override_grammar/basic)") from None
    except ConfigCompositionException as err:
        _check_overrides(overrides, None)
        keys = _keys()
        lines = [_unknown(o, _split(o)[1], keys) for o in overrides
                 if not _split(o)[0] and _split(o)[1] not in keys]
        raise ConfigError("nav: " + "\nnav: ".join(lines) if lines else f"nav: bad override in {overrides}: {err}") from None
    except HydraException as err:
        raise ConfigError(f"nav: bad override in {overrides}: {err}") from None
    _check_overrides(overrides, cfg)
    check_nav_config(cfg)
    return cfg


# ---- help ------------------------------------------------------------------------------------------------

def _comments() -> dict[str, str]:
    """Dotted key -> the comment on its line in conf/nav/default.yaml."""
    out, stack = {}, []
    for line in NAV_CONFIG.read_text().splitlines():
        m = re.match(r"^(\s*)([A-Za-z_][\w]*):\s*([^#]*?)\s*(?:#\s*(.*))?$", line)
        if not m:
            continue
        depth = len(m.group(1)) // 2
        stack[depth:] = [m.group(2)]
        if m.group(4):
            out[".".join(stack)] = m.group(4)
    return out


def settings_help() -> str:
    """The settings, ``key=default  comment`` one a line, for the commands' --help."""
    cfg = _compose([])
    comments = _comments()
    rows = []
    for key in config_keys(cfg):
        value = OmegaConf.select(cfg, key)
        if isinstance(value, DictConfig):
            continue
        rows.append((f"{key}={shown(value, compact=True)}", comments.get(key, "")))
    width = max(len(k) for k, _ in rows)
    lines = [f"settings (key=value overrides of {NAV_CONFIG.relative_to(CONF_DIR.parent.parent)}, Hydra's grammar):"]
    lines += [f"  {k:<{width}}  {c}".rstrip() for k, c in rows]
    return "\n".join(lines)
