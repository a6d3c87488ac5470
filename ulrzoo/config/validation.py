"""The checks a run makes before any work: overrides known, choices made, values of the right type and range,
parts compatible, sizes consistent, files present.

Composing lives in ulrzoo.config.compose, the recipe's own consistency in ulrzoo.config.plan; the names below are
re-exported so that ``from ulrzoo.config.validation import compose, ConfigError`` keeps working.
"""

from __future__ import annotations

import difflib
import inspect
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from ulrzoo.config.compose import CONF_DIR, choices, compose, config_keys, is_group, is_per_backbone, nearest_keys  # noqa: F401  (re-exported)
from ulrzoo.config.identity import override_key
from ulrzoo.config.plan import PIPELINES, STAGES, Plan
from ulrzoo.core.errors import ConfigError, unseen_keys
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.models.native_size import check_native_config, is_native_sr, prime_steps
from ulrzoo.weights.lookup import WeightNeed, missing_lines, needed_weights, weight_settings

__all__ = ["CONF_DIR", "ConfigError", "PIPELINES", "STAGES", "VALUE_RULES", "check_choices", "check_overrides",
           "check_values", "check_weights", "check_writable", "choices", "compose", "validate"]


# ---- values: type and range of every numeric or boolean key a user sets ----------------------------------

@dataclass(frozen=True)
class Rule:
    """What a key accepts: ``test(value)`` is True for a good value; ``allowed`` says it in words."""

    test: Callable[[object], bool]
    allowed: str


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and v == v  # NaN is not a number here


def integer(low: int | None = None, high: int | None = None, null: bool = False) -> Rule:
    words = ("an integer" + (f" >= {low}" if low is not None and high is None else "")
             + (f" in [{low}, {high}]" if low is not None and high is not None else ""))
    return Rule(lambda v: (null and v is None) or (_is_int(v) and (low is None or v >= low)
                                                   and (high is None or v <= high)),
                words + (" or null" if null else ""))


def number(low: float | None = None, high: float | None = None, low_open: bool = False,
           high_open: bool = False) -> Rule:
    def ok(v) -> bool:
        return _is_number(v) and (low is None or (v > low if low_open else v >= low)) \
            and (high is None or (v < high if high_open else v <= high))
    if high is None:
        words = f"a number {'>' if low_open else '>='} {low}" if low is not None else "a number"
    else:
        words = f"a number in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    return Rule(ok, words)


BOOLEAN = Rule(lambda v: isinstance(v, bool), "true or false")
# Lightning's limit_*_batches: null (all), a count of batches, or a fraction of them.
BATCHES = Rule(lambda v: v is None or (_is_int(v) and v >= 1) or (_is_number(v) and 0.0 < v <= 1.0),
               "null (every batch), an integer >= 1 (batches) or a fraction in (0, 1]")

# Lightning's devices: a count, -1 / "auto" (all), or the device ids (a list, or "0,1").
DEVICES = Rule(lambda v: (_is_int(v) and (v >= 1 or v == -1)) or v == "auto"
               or (isinstance(v, str) and all(p.strip().isdigit() for p in v.split(",")) and bool(v.strip(", ")))
               or (isinstance(v, ListConfig | list) and len(v) > 0 and all(_is_int(i) and i >= 0 for i in v)),
               "an integer >= 1, -1 or auto (every device), or device ids such as [0, 1] or \"0,1\"")

# The HR stage's epochs: one count for every backbone, or per backbone with a `default` for the others
# (`{default: 40, sam: 80}`, read by conf/pipeline/hr_seg.yaml through the ulrzoo_for_seg resolver).
HR_SEG_EPOCHS = Rule(lambda v: (_is_int(v) and v >= 0) or (
    is_per_backbone(v) and all(_is_int(n) and n >= 0 for n in v.values())),
    "an integer >= 0, or a mapping such as {default: 40, sam: 80} (a backbone name or default -> an integer >= 0)")

# The one table of value checks. A key absent from the config (disc=null, an optimiser without betas) is
# skipped; `x.*` checks every entry of the mapping or list x; a key whose value is an interpolation is checked
# where it points (scale.batch_size, not data.batch_size), so one bad value gives one line.
VALUE_RULES: tuple[tuple[str, Rule], ...] = (
    ("seed", integer(0, 2**32 - 1)),                        # numpy / Lightning seeds are 32-bit
    ("num_classes", Rule(lambda v: _is_int(v) and v >= len(CLASS_NAMES),
                         f"an integer >= {len(CLASS_NAMES)} (every dataset labels the paper's {len(CLASS_NAMES)} "
                         "classes, ulrzoo.data.classes)")),
    ("ignore_index", integer()),
    ("count_background", BOOLEAN),
    ("retrain", BOOLEAN), ("stage.retrain", BOOLEAN),
    ("grid_rows", integer(0)),
    ("scale.hr", integer(1)), ("scale.sr_in", integer(1)), ("scale.native_sr_out", integer(1)),
    ("scale.batch_size", integer(1)),
    ("scale.epochs.hr_seg", HR_SEG_EPOCHS), ("scale.epochs.sr_pretrain", integer(0)), ("scale.epochs.joint", integer(0)),
    ("scale.limit_train_batches", BATCHES), ("scale.limit_val_batches", BATCHES),
    ("scale.rrdb.*", integer(1)),
    ("scale.resnet_depth", Rule(lambda v: v in (18, 34, 50, 101, 152) and _is_int(v), "one of 18, 34, 50, 101, 152")),
    ("degrade.lr_size", integer(1)), ("degrade.quantize", BOOLEAN),
    ("degrade.full_well", number(0.0, low_open=True)), ("degrade.read_noise", number(0.0)),
    ("degrade.gamma", Rule(lambda v: v is None or (_is_number(v) and v > 0), "a number > 0 or null")),
    ("data.splits.train", integer(0, null=True)), ("data.splits.val", integer(0, null=True)),
    ("data.splits.test", integer(1, null=True)),            # the test split is what a run reports
    ("data.batch_size", integer(1)), ("data.eval_batch_size", integer(1, null=True)),
    ("data.num_workers", integer(0)), ("data.depth", BOOLEAN), ("data.seed", integer(0, 2**32 - 1)),
    ("pipeline.alpha", number(0.0, 1.0)), ("pipeline.weights.*", number(0.0)), ("pipeline.max_epochs", integer(0)),
    ("pipeline.kd_temperature", number(0.0, low_open=True)),
    ("optim.lr", number(0.0, low_open=True)), ("optim.weight_decay", number(0.0)),
    ("optim.betas.*", number(0.0, 1.0, high_open=True)), ("optim.momentum", number(0.0)),
    ("disc.base_channels", integer(1)), ("disc.num_layers", integer(1)),
    ("checkpoint.every_n_train_steps", integer(1, null=True)),
    ("weights.allow_random", BOOLEAN), ("weights.search_caches", BOOLEAN), ("scale.allow_random_weights", BOOLEAN),
    ("scale.vit.embed_dim", integer(1, null=True)), ("scale.vit.depth", integer(1, null=True)),
    ("scale.vit.num_heads", integer(1, null=True)), ("scale.vit.window_size", integer(1)),
    ("scale.vit.patch_size", integer(1)), ("scale.lr", number(0.0, low_open=True)),
    ("scale.sr_bicubic_skip", BOOLEAN), ("sr.bicubic_skip", BOOLEAN), ("seg.train_encoder", BOOLEAN),
    ("data.dataset.seed", integer(0, 2**32 - 1)), ("disc.num_classes", integer(0)),
    ("seg.output_stride", Rule(lambda v: v in (8, 16) and _is_int(v), "8 or 16")),
    ("seg.drop_path_rate", number(0.0, 1.0, high_open=True)), ("seg.bn_eps", number(0.0, low_open=True)),
    ("seg.stage_norms", BOOLEAN),
    ("seg.head", Rule(lambda v: v in ("conv", "sam_decoder", "ham", "mlp"),   # each backbone refuses the other's
                      "conv or sam_decoder (seg=sam), ham or mlp (seg=dformer)")),
    ("seg.adapter_init", Rule(lambda v: v in ("zero", "official"), "zero or official (seg=sam)")),
    ("seg.img_size", integer(16)),
    ("trainer.devices", DEVICES), ("trainer.log_every_n_steps", integer(1)),
    ("trainer.num_sanity_val_steps", integer(-1)), ("trainer.deterministic", Rule(
        lambda v: isinstance(v, bool) or v == "warn", "true, false or warn")),
    ("trainer.enable_progress_bar", BOOLEAN), ("trainer.enable_model_summary", BOOLEAN),
    ("logger.csv", BOOLEAN), ("logger.tensorboard", BOOLEAN), ("logger.wandb.enabled", BOOLEAN),
    ("logger.wandb.log_images", BOOLEAN),
)


def shown(value, compact: bool = False) -> str:
    """A value as the user typed it on the command line (``compact``: containers without quotes and spaces,
    as in ``key=[1,2]``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, DictConfig | ListConfig):
        text = str(OmegaConf.to_container(value))
        return text.replace("'", "").replace(" ", "") if compact else text
    return str(value)


def _kind(value) -> str:
    if isinstance(value, ListConfig | list):
        return "a list"
    if isinstance(value, DictConfig | dict):
        return "a mapping"
    return {bool: "a boolean", str: "a string"}.get(type(value), type(value).__name__)


def _entries(cfg: DictConfig, key: str):
    """(dotted key, node holder, leaf) for `key`, or for every entry of it when it ends in `.*`."""
    if key.endswith(".*"):
        node = OmegaConf.select(cfg, key[:-2], default=None)
        if isinstance(node, DictConfig):
            return [(f"{key[:-2]}.{k}", node, k) for k in node.keys()]
        if isinstance(node, ListConfig):
            return [(f"{key[:-2]}.{i}", node, i) for i in range(len(node))]
        return []
    parent, _, leaf = key.rpartition(".")
    holder = OmegaConf.select(cfg, parent, default=None) if parent else cfg
    return [(key, holder, leaf)] if isinstance(holder, DictConfig) and leaf in holder else []


def check_values(cfg: DictConfig) -> None:
    """Every key of VALUE_RULES that the config holds has a value of the right type and range, and the sizes
    fit each other; one ConfigError lists every bad key with its value and what is allowed."""
    bad = []
    for pattern, rule in VALUE_RULES:
        for key, holder, leaf in _entries(cfg, pattern):
            if isinstance(holder, DictConfig) and OmegaConf.is_interpolation(holder, leaf):
                continue  # checked at its source
            value = holder[leaf]
            if not rule.test(value):
                got = "" if _is_number(value) or value is None or _kind(value) in rule.allowed else f", got {_kind(value)}"
                bad.append(f"{key}={shown(value)}: must be {rule.allowed}{got}")
    if len(bad) == 1:
        raise ConfigError(bad[0])
    if bad:
        raise ConfigError("\n".join([f"{len(bad)} invalid values:", *("  " + b for b in bad)]))
    hr, sr_in, lr_size = int(cfg.scale.hr), int(cfg.scale.sr_in), int(cfg.degrade.lr_size)
    if hr % sr_in:  # the SR config's scale is hr / sr_in for every pipeline (conf/sr/rrdb.yaml)
        raise ConfigError(f"scale.hr={hr} is not a multiple of scale.sr_in={sr_in}: the SR network upscales its "
                          f"input by an integer factor; allowed: a multiple of {sr_in} such as "
                          f"{max(sr_in, hr - hr % sr_in)} or {hr - hr % sr_in + sr_in}")
    if lr_size >= hr:
        raise ConfigError(f"degrade.lr_size={lr_size} must be smaller than scale.hr={hr}")
    check_native_config(cfg)   # sr=rrdb_native: scale.native_sr_out = degrade.lr_size * 2^k, at most scale.hr
    ignore, n = int(cfg.ignore_index), int(cfg.num_classes)
    if 0 <= ignore < n:
        raise ConfigError(f"ignore_index={ignore} is a class (num_classes={n}): it must lie outside [0, {n}), "
                          "e.g. 255")


# ---- overrides: a `+key` must add something the run reads ---------------------------------------------------

def _constructor_args(cfg: DictConfig, key: str) -> tuple[bool, list[str]]:
    """(whether `key` is an argument of the class its parent node instantiates, e.g. `+trainer.detect_anomaly=true`;
    that class's argument names as dotted keys, for the suggestions)."""
    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(cfg, parent, default=None) if parent else None
    if not isinstance(node, DictConfig) or "_target_" not in node:
        return False, []
    from hydra.utils import get_object

    try:
        params = inspect.signature(get_object(str(node._target_))).parameters
    except Exception:  # noqa: BLE001  (cannot tell: instantiating it will say)
        return True, []
    takes = leaf in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    return takes, [f"{parent}.{name}" for name, p in params.items()
                   if p.kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)]


def _backbone_entry(cfg: DictConfig, key: str) -> bool:
    """Whether `key` adds a backbone's entry to a per-backbone value (`+scale.epochs.hr_seg.deeplab=60` beside
    its `default`), which the ulrzoo_for_seg resolver reads."""
    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(cfg, parent, default=None) if parent else None
    return is_per_backbone(node) and leaf in choices("seg")


def check_overrides(cfg: DictConfig, overrides=()) -> None:
    """An appended key (`+key=value`, `++key=value` of a new key) must be a config group choice (`+pipeline=`,
    `+seg=`, `+sweep=`), an argument of the class its node builds or a backbone's entry of a per-backbone value:
    anything else is read by nothing, yet makes a separate run folder. One ConfigError lists them with the
    nearest valid keys."""
    appended = [str(o) for o in overrides if str(o).startswith("+") and "=" in str(o)
                and not is_group(str(o).split("=", 1)[0])]
    if not appended:
        return
    base_keys = None
    if any(o.startswith("++") for o in appended):  # `++key` only adds when the key is new: compare without them
        base_keys = set(config_keys(compose([str(o) for o in overrides if not str(o).startswith("++")])))
    added = [override_key(o) for o in appended]
    # candidates: the config's keys less the appended ones and the nodes they created (`pipline` of `+pipline.x`)
    keys = [k for k in config_keys(cfg) if not k.startswith("hydra")
            and not any(a == k or a.startswith(k + ".") for a in added)]
    lines = []
    for override, key in zip(appended, added):
        if base_keys is not None and override.startswith("++") and key in base_keys:
            continue  # an ordinary override of an existing key
        if _backbone_entry(cfg, key):
            continue
        takes, arguments = _constructor_args(cfg, key)
        if takes:
            continue
        near = nearest_keys(key, list(dict.fromkeys(keys + arguments)))
        value = override.split("=", 1)[1]
        fix = "" if not near or not _similar(key, near[0]) else \
            f" (e.g. {near[0]}={value}, without the '+')" if near[0] in keys else f" (e.g. +{near[0]}={value})"
        hint = f"; nearest: {', '.join(near)}{fix}" if near else \
            "; no similar key (list them with: python -m ulrzoo +pipeline=P +seg=S --cfg job)"
        lines.append(f"{override}: {key} is not a key of the config, so nothing would read it{hint}")
    if lines:
        raise ConfigError("\n".join([*lines, "('+' adds a new key: the ones ulrzoo reads are the choices +pipeline=, "
                                      "+seg=, +sweep= and arguments of a part's class, e.g. +trainer.detect_anomaly=true)"]))


def _similar(key: str, other: str) -> bool:
    """Close enough to offer `other` as the fix itself (a typo, not just the best of poor matches)."""
    return key.rsplit(".", 1)[-1] == other.rsplit(".", 1)[-1] or difflib.SequenceMatcher(None, key, other).ratio() >= 0.8


# ---- folders: the run writes to paths.output_dir and paths.cache_dir ----------------------------------------

PATH_SETTINGS = {"paths.output_dir": "ULRZOO_OUTPUT", "paths.cache_dir": "ULRZOO_CACHE"}


def unwritable(folder: str | Path) -> str | None:
    """Why `folder` cannot be created or written by this process (None: it can)."""
    path = Path(folder).absolute()
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return "permission denied" if probe == path else f"permission denied in {probe}"
    return None


def unwritable_on_trial(folder: str | Path) -> str | None:
    """As `unwritable`, then proved: a throw-away file in `folder`'s nearest existing folder (a read-only mount or
    an ACL can refuse what the permission bits allow). For commands that check their out= before any work."""
    why = unwritable(folder)
    if why is not None:
        return why
    probe = Path(folder).absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as err:
        return err.strerror or type(err).__name__
    return None


def folder_message(setting: str, folder: str | Path, why: str) -> str:
    """The one line for a folder the run cannot write: which folder, why, and the setting that moves it."""
    return (f"cannot write to {folder} ({setting}): {why}; make it writable, or move it with {setting}=DIR "
            f"(or ${PATH_SETTINGS.get(setting, '')})" if setting in PATH_SETTINGS else
            f"cannot write to {folder} ({setting}): {why}; make it writable, or set {setting}=DIR")


def check_writable(cfg: DictConfig, settings=tuple(PATH_SETTINGS)) -> None:
    """The folders a run writes (paths.output_dir, paths.cache_dir) can be made and written: a PermissionError
    after the stages trained is the worst time to learn it. The CLI checks before Hydra makes the run folder."""
    for setting in settings:
        folder = OmegaConf.select(cfg, setting, default=None)
        why = unwritable(folder) if folder else None
        if why:
            raise ConfigError(folder_message(setting, Path(folder).absolute(), why))


def check_choices(cfg: DictConfig) -> None:
    """`pipeline` and `seg` must be chosen; say how and list the valid names."""
    missing = [g for g in ("pipeline", "seg") if OmegaConf.is_missing(cfg, g)]
    if missing:
        lines = [f"missing choice: {', '.join('+' + g + '=NAME' for g in missing)}"]
        lines.append(f"  +pipeline: {', '.join(PIPELINES)}   (stages, trained on demand: {', '.join(STAGES)})")
        lines.append(f"  +seg: {', '.join(choices('seg'))}")
        lines.append("example: python -m ulrzoo +pipeline=fjl +seg=sam")
        raise ConfigError("\n".join(lines))


def check_weights(cfg: DictConfig, plan: Plan | None = None, parts: tuple[str, ...] | None = None) -> list[WeightNeed]:
    """Check that every pretrained file the run needs is here, before anything trains.

    ``parts`` (config groups such as ``("afe",)``) replaces the plan's parts, for a tool that builds only
    some of a run's parts (the privacy attacker builds the SR and the perceptual network).

    Missing files with ``weights.allow_random=false`` (the paper scale): one ConfigError listing them all
    with how to obtain each. With ``weights.allow_random=true`` (the quick scale): one warning listing the
    files not yet reported in this process. Either way the resolver gave the models None for those files,
    so the models themselves stay quiet. Returns the needs.
    """
    needs = needed_weights(cfg, parts if parts is not None else (plan or Plan.from_config(cfg)).config_parts)
    missing = [n for n in needs if n.missing]
    if not missing:
        return needs
    weights_dir, search_caches, allow_random = weight_settings(cfg)
    searched = f"{weights_dir}" + (" and the torch hub / Hugging Face caches" if search_caches else "")
    if not allow_random:
        raise ConfigError("\n".join(
            [f"{len(missing)} pretrained file(s) missing (looked in {searched}):", *missing_lines(missing, weights_dir),
             "Put them there (paths.weights_dir / $ULRZOO_WEIGHTS), or set weights.allow_random=true to start "
             "those parts from random weights. List them with: ulrzoo weights <the run's overrides>"]))
    new = set(unseen_keys(("ulrzoo.weights", n.key) for n in missing))
    fresh = [n for n in missing if ("ulrzoo.weights", n.key) in new]
    if fresh:
        warnings.warn("\n".join(
            [f"{len(fresh)} pretrained file(s) not found (looked in {searched}); these parts start from RANDOM "
             "weights (weights.allow_random=true):", *missing_lines(fresh, weights_dir)]), UserWarning, stacklevel=3)
    return needs


# Keys whose value is a pretrained file (or folder) a part loads when it is built: PART_INIT_KEYS of every part,
# the RADIO clone, the image metrics' backbones.
FILE_KEYS = ("checkpoint", "encoder_weights", "weights", "repo_dir", "lpips_weights", "fid_weights")


def _explicit_files(node: DictConfig, out: dict[str, str]) -> None:
    """``full key -> path`` of every FILE_KEYS value under ``node`` given as a literal path (an override such
    as ``seg.checkpoint=PATH``), not through ``${ulrzoo_weight:...}`` (check_weights looks those up)."""
    raw = OmegaConf.to_container(node, resolve=False)
    for key, value in raw.items():
        if key in FILE_KEYS and isinstance(value, str) and value.strip() and not OmegaConf.is_interpolation(node, key):
            out[node._get_full_key(key)] = value
        elif isinstance(value, dict) or (isinstance(value, str) and OmegaConf.is_interpolation(node, key)
                                         and "ulrzoo_weight" not in value):
            try:
                child = node[key]  # a linked node (afe: ${scale.agglomerative}) is checked where it lives
            except Exception:  # noqa: BLE001  (a value that does not resolve is check_values' to report)
                continue
            if isinstance(child, DictConfig):
                _explicit_files(child, out)


def check_init_files(cfg: DictConfig, plan: Plan | None = None) -> None:
    """An explicitly given pretrained file (``seg.checkpoint=PATH``) must exist, before any stage trains: the
    part would otherwise fail to build only once its stage is reached."""
    found: dict[str, str] = {}
    for part in (plan or Plan.from_config(cfg)).config_parts:
        node = cfg.get(part)
        if isinstance(node, DictConfig):
            _explicit_files(node, found)
    missing = {k: v for k, v in found.items() if not Path(v).expanduser().exists()}
    if missing:
        shown = "; ".join(f"{k}={v}" for k, v in missing.items())
        raise ConfigError(f"{shown}: no such file ({'they are' if len(missing) > 1 else 'it is'} read when the "
                          "part is built): give an existing file, or drop the override to use the registry's file "
                          "(ulrzoo weights <the run's overrides> lists them)")


def validate(cfg: DictConfig, overrides=()) -> Plan:
    """Fail before any work on combinations that cannot run, naming the keys; returns the run's plan."""
    check_overrides(cfg, overrides)
    check_choices(cfg)
    check_values(cfg)
    seg = cfg.seg
    if seg.get("unavailable"):
        raise ConfigError(f"seg={seg.name}: {seg.unavailable}")
    if cfg.data.get("depth") and seg.get("rgb_only", True):
        raise ConfigError(f"data.depth=true feeds a depth stream, but seg={seg.name} is RGB-only; "
                          "use +seg=dformer or set data.depth=false")
    if seg.get("depth_source") == "depth" and not cfg.data.get("depth"):
        raise ConfigError("seg.depth_source=depth needs depth in the data: set data.depth=true")
    plan = Plan.from_config(cfg, overrides)
    hr = int(cfg.scale.hr)
    if plan.sr_in is not None and not is_native_sr(cfg):   # the native generator's sizes: check_values
        if hr % plan.sr_in:
            raise ConfigError(f"{hr} is not a multiple of {plan.sr_in} (scale.hr must be a multiple of scale.sr_in)")
        factor = hr // plan.sr_in
        if cfg.sr.get("name") == "shuffle":   # x2 and x3 pixel-shuffle stages (the quick privacy attacker's)
            try:
                prime_steps(factor)
            except ValueError:
                raise ConfigError(f"scale.hr/degrade.lr_size = {factor} must be a product of 2s and 3s for sr=shuffle") from None
        elif factor & (factor - 1):
            raise ConfigError(f"scale.hr/scale.sr_in = {factor} must be a power of two for the RRDB generator")
    check_init_files(cfg, plan)
    check_weights(cfg, plan)  # last: only a config that can run needs its files
    return plan
