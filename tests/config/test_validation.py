"""Bad input stops before anything trains, in one message naming the key, the value and what is allowed.

Issue #14 items 7 (types and ranges; eval's unknown data config), 8 (an unknown `+key`) and 13 (read-only
output or cache folders), run through the CLI as a user would, plus the table behind them; and a stage whose
training fails before its first checkpoint leaves no folder in the cache.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.plan import PIPELINES, Plan
from ulrzoo.config.stages import ensure_stage
from ulrzoo.config.validation import VALUE_RULES, ConfigError, check_overrides, check_values, compose, validate
from ulrzoo.zoo.registry import load_zoo

from helpers.paths import REPO

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", "WANDB_SILENT": "true"}


def _run(module: str, *args: str, env=None, prefix=(), **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, sys.executable, "-m", *module.split(), *args], capture_output=True, text=True,
                          timeout=600, cwd=REPO, env=env or ENV, **kwargs)


def _pp(tiny, root: Path) -> list[str]:
    """PP x DeepLab at the tiny scale (PP has no discriminator: the tiny disc.* overrides are dropped)."""
    return ["+pipeline=pp", "+seg=deeplab", *[o for o in tiny(root) if not o.startswith("disc.")]]


def _stage_folders(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.iterdir() if p.is_dir()) if cache.exists() else []


def _error_lines(stderr: str) -> list[str]:
    assert "Traceback" not in stderr, stderr
    return [line for line in stderr.strip().splitlines() if line.strip()]


# ---- item 7: types and ranges, through the CLI ---------------------------------------------------------------

@pytest.mark.parametrize("override, message", [
    ("scale.batch_size=abc", "scale.batch_size=abc: must be an integer >= 1, got a string"),
    ("seed=abc", "seed=abc: must be an integer in [0, 4294967295], got a string"),
    ("num_classes=1", "num_classes=1: must be an integer >= 14"),
    # the tiny scale feeds the SR network 8 px: 60 = 7.5 x 8; the nearest multiples are 56 and 64
    ("scale.hr=60", "scale.hr=60 is not a multiple of scale.sr_in=8: the SR network upscales its input by an "
                    "integer factor; allowed: a multiple of 8 such as 56 or 64"),
    ("optim.lr=-1", "optim.lr=-1: must be a number > 0"),
])
def test_cli_bad_value_is_one_line_and_leaves_no_stage_folder(tmp_path, tiny, override, message):
    out = _run("ulrzoo", *_pp(tiny, tmp_path), override)
    assert out.returncode == 2, out.stderr
    lines = _error_lines(out.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"config error: {message}"), lines
    assert _stage_folders(tmp_path / "cache") == []   # before: cache/hr_seg-<key>/ with a config.yaml


def test_cli_stage_failing_before_a_checkpoint_leaves_no_folder(tmp_path, tiny):
    """A config that validates but whose stage fails once its folder exists (the data cannot be paired)."""
    same = tmp_path / "frames"
    same.mkdir()
    out = _run("ulrzoo", *[o for o in _pp(tiny, tmp_path) if not o.startswith("data.")],
               "data=folder", f"data.images={same}", f"data.labels={same}",
               "data.fractions={train: 0.5, val: 0.25, test: 0.25}")
    assert out.returncode != 0
    assert "images and labels are the same folder" in out.stderr
    assert _stage_folders(tmp_path / "cache") == []   # before: cache/hr_seg-<key>/ holding config.yaml


# ---- item 7: the table -----------------------------------------------------------------------------------------

BASE = ["+pipeline=fjl", "+seg=deeplab"]


@pytest.mark.parametrize("override, message", [
    ("scale.epochs.joint=-1", "scale.epochs.joint=-1: must be an integer >= 0"),
    ("scale.epochs.hr_seg=2.5", "scale.epochs.hr_seg=2.5: must be an integer >= 0"),
    ("scale.epochs.hr_seg.sam=-1", "scale.epochs.hr_seg={'default': 40, 'sam': -1}: must be an integer >= 0, or a mapping"),
    ("scale.limit_train_batches=0", "scale.limit_train_batches=0: must be null (every batch), an integer >= 1"),
    ("scale.limit_val_batches=1.5", "scale.limit_val_batches=1.5: must be null"),
    ("degrade.lr_size=abc", "degrade.lr_size=abc: must be an integer >= 1, got a string"),
    ("data.splits.train=-3", "data.splits.train=-3: must be an integer >= 0 or null"),
    ("data.splits.test=0", "data.splits.test=0: must be an integer >= 1 or null"),
    ("pipeline.alpha=abc", "pipeline.alpha=abc: must be a number in [0.0, 1.0], got a string"),
    ("pipeline.alpha=1.5", "pipeline.alpha=1.5: must be a number in [0.0, 1.0]"),
    ("pipeline.weights.fea=-0.01", "pipeline.weights.fea=-0.01: must be a number >= 0"),
    ("optim.betas=[0.9,1.0]", "optim.betas.1=1.0: must be a number in [0.0, 1.0)"),
    ("optim.weight_decay=-1", "optim.weight_decay=-1: must be a number >= 0"),
    ("grid_rows=-1", "grid_rows=-1: must be an integer >= 0"),
    ("data.depth=1", "data.depth=1: must be true or false"),
    ("retrain=yes", "retrain=yes: must be true or false, got a string"),
    ("checkpoint.every_n_train_steps=0", "checkpoint.every_n_train_steps=0: must be an integer >= 1 or null"),
    ("scale.rrdb.num_block=0", "scale.rrdb.num_block=0: must be an integer >= 1"),
    ("scale.resnet_depth=19", "scale.resnet_depth=19: must be one of 18, 34, 50, 101, 152"),
    ("disc.base_channels=0", "disc.base_channels=0: must be an integer >= 1"),
    ("trainer.devices=0", "trainer.devices=0: must be an integer >= 1, -1 or auto"),
    ("seed=-1", "seed=-1: must be an integer in [0, 4294967295]"),
    ("ignore_index=3", "ignore_index=3 is a class (num_classes=14): it must lie outside [0, 14)"),
    ("degrade.lr_size=64", "degrade.lr_size=64 must be smaller than scale.hr=64"),
])
def test_each_rule_names_key_value_and_what_is_allowed(override, message):
    with pytest.raises(ConfigError) as err:
        validate(compose(BASE + [override]), BASE + [override])
    assert str(err.value).startswith(message), str(err.value)


def test_every_bad_value_in_one_message():
    overrides = BASE + ["seed=1.5", "optim.lr=abc", "scale.batch_size=0"]
    with pytest.raises(ConfigError) as err:
        check_values(compose(overrides))
    assert str(err.value).splitlines() == [
        "3 invalid values:", "  seed=1.5: must be an integer in [0, 4294967295]",
        "  scale.batch_size=0: must be an integer >= 1", "  optim.lr=abc: must be a number > 0.0, got a string"]


@pytest.mark.parametrize("override", [
    "scale.limit_train_batches=null", "scale.limit_train_batches=3", "scale.limit_train_batches=0.25",
    "scale.limit_train_batches=1.0", "data.splits.train=null", "data.splits.val=0", "scale.epochs.joint=0",
    "optim.lr=1e20", "pipeline.alpha=0", "pipeline.alpha=1", "seed=4294967295", "trainer.devices=auto",
    "trainer.devices=[0,1]", "trainer.devices=-1", "checkpoint.every_n_train_steps=null", "num_classes=20",
    "scale.hr=128",
])
def test_boundary_values_pass(override):
    validate(compose(BASE + [override]), BASE + [override])


# Plain values that are framework wiring, not settings a user tunes (a wrong one fails at once, by name).
NOT_USER_SETTINGS = ("_partial_", "pipeline.is_stage", "seg.rgb_only", "callbacks.", "logger.build.")


@pytest.mark.parametrize("overrides", [[f"+pipeline={p}", f"+seg={s}"] + extra for p in PIPELINES + ("hr_seg",)
                                       for s in ("deeplab", "sam", "dformer") for extra in ([], ["scale=paper"])])
def test_every_numeric_or_boolean_setting_has_a_rule(overrides):
    """A number or switch added to conf/ gets a rule in config.VALUE_RULES (or is listed above as wiring)."""
    cfg = compose(overrides)
    covered = set()
    for pattern, _ in VALUE_RULES:
        if pattern.endswith(".*"):
            node = OmegaConf.select(cfg, pattern[:-2], default=None)
            covered |= {f"{pattern[:-2]}.{k}" for k in (node.keys() if isinstance(node, DictConfig) else
                                                        range(len(node)) if node is not None else [])}
        covered.add(pattern)
    missing = []

    def walk(node: DictConfig, prefix: str) -> None:
        for key in node.keys():
            path = f"{prefix}{key}"
            if OmegaConf.is_interpolation(node, key) or OmegaConf.is_missing(node, key):
                continue
            value = node[key]
            if isinstance(value, DictConfig):   # a rule of the mapping itself covers its entries (scale.epochs.hr_seg)
                walk(value, path + ".")
            elif isinstance(value, bool | int | float) and path not in covered \
                    and not any(path.startswith(f"{c}.") for c in covered) \
                    and not any(path.endswith(w) or path.startswith(w) for w in NOT_USER_SETTINGS):
                missing.append(path)

    walk(cfg, "")
    assert missing == []


# ---- item 7: eval with a data config that does not exist ------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, tiny) -> Path:
    root = tmp_path_factory.mktemp("run")
    out = _run("ulrzoo", *_pp(tiny, root))
    assert out.returncode == 0, out.stderr[-3000:]
    return next(p.parent for p in (root / "out" / "runs").rglob("results.json"))


def test_eval_unknown_data_lists_the_choices(tiny_run):
    out = _run("ulrzoo eval", f"ckpt={tiny_run}", "data=nonexistentdata")
    assert out.returncode == 2
    data_configs = ", ".join(sorted(f[:-5] for f in os.listdir(REPO / "ulrzoo" / "conf" / "data") if f.endswith(".yaml")))
    assert _error_lines(out.stderr) == [
        f"error: data=nonexistentdata: there is no config 'data/nonexistentdata'; the choices of data are: {data_configs}"]


def test_compose_errors_are_config_errors():
    with pytest.raises(ConfigError, match=r"^\+seg=nope: there is no config 'seg/nope'; the choices of seg are: "
                                          r"deeplab, dformer, sam$"):
        compose(["+pipeline=fjl", "+seg=nope"])
    with pytest.raises(ConfigError, match=r"^data\.splitz\.test: not a key of the config; nearest: data\.splits\.test"):
        compose(["+pipeline=fjl", "+seg=sam", "data.splitz.test=3"])
    with pytest.raises(ConfigError, match=r"^data\.splits\.train=\[1: the override does not parse"):
        compose(["data.splits.train=[1"])


# ---- item 8: an unknown +key ----------------------------------------------------------------------------------

def test_cli_unknown_plus_keys_are_an_error_naming_the_nearest(tmp_path, tiny):
    out = _run("ulrzoo", *_pp(tiny, tmp_path), "+foo=1", "+pipline.alpha=0.5")
    assert out.returncode == 2
    lines = _error_lines(out.stderr)
    assert lines[0].startswith("config error: +foo=1: foo is not a key of the config, so nothing would read it")
    assert lines[1].startswith("+pipline.alpha=0.5: pipline.alpha is not a key of the config, so nothing would read "
                               "it; nearest: pipeline.alpha,") and "(e.g. pipeline.alpha=0.5, without the '+')" in lines[1]
    assert len(lines) == 3 and lines[2].startswith("('+' adds a new key")
    assert _stage_folders(tmp_path / "cache") == [] and not list((tmp_path / "out").rglob("results.json"))


@pytest.mark.parametrize("override, nearest", [
    ("+scale.batchsize=4", "scale.batch_size"),
    ("+pipline=fjl", "pipeline"),
    ("+trainer.detect_anomly=true", "trainer.detect_anomaly"),   # a Trainer argument the config does not set
    ("++pipline.alpha=0.5", "pipeline.alpha"),
])
def test_typos_name_the_key_meant(override, nearest):
    overrides = BASE + [override]
    with pytest.raises(ConfigError, match=rf"nearest: {nearest.replace('.', '[.]')}[,)\s]"):
        check_overrides(compose(overrides), overrides)


@pytest.mark.parametrize("override", ["+trainer.detect_anomaly=true", "+optim.amsgrad=true", "++pipeline.alpha=0.5",
                                      "~afe"])
def test_deliberate_additions_pass(override):
    """An argument of the class a node builds, `++` on an existing key, a deletion: all read by the run."""
    overrides = BASE + [override]
    check_overrides(compose(overrides), overrides)


def test_zoo_entries_and_sweeps_append_only_what_is_read():
    for entry in load_zoo().values():
        overrides = list(entry.overrides) + [f"zoo={entry.name}"]
        cfg = compose(overrides)
        check_overrides(cfg, overrides)
        check_values(cfg)
    sweeps = sorted(f[:-5] for f in os.listdir(REPO / "sweeps" / "sweep") if f.endswith(".yaml"))
    assert sweeps
    for name in sweeps:
        overrides = [f"+sweep={name}"]
        check_overrides(compose(overrides), overrides)


# ---- item 13: folders the run cannot write --------------------------------------------------------------------

NOBODY = 65534


def _as_other_user(env: dict) -> dict | None:
    """How to start the CLI as a user whom permissions bind: this one, or `nobody` when this one is root (for
    whom they do not). None when no way works here (e.g. the interpreter lies in root's home)."""
    if os.geteuid() != 0:
        return {}
    ways = [dict(user=NOBODY, group=NOBODY, extra_groups=[])]
    if shutil.which("setpriv"):
        ways.append(dict(prefix=["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]))
    for way in ways:
        kwargs = dict(way)
        prefix = kwargs.pop("prefix", [])
        try:
            probe = subprocess.run([*prefix, sys.executable, "-c", "import os, ulrzoo.config.validation; print(os.getuid())"],
                                   capture_output=True, text=True, cwd=REPO, env=env, timeout=120, **kwargs)
        except OSError:
            continue
        if probe.returncode == 0 and probe.stdout.strip() == str(NOBODY):
            return way
    return None


@pytest.fixture
def other_user():
    """(a scratch folder, the _run arguments that start the CLI as a user whom permissions bind).

    The folder is made outside pytest's tmp (mode 0700 under root) so that user can reach it."""
    base = Path(tempfile.mkdtemp(prefix="ulrzoo-readonly-", dir="/tmp"))
    os.chmod(base, 0o777)
    home = base / "home"
    home.mkdir()
    os.chmod(home, 0o777)
    env = {**ENV, "HOME": str(home), "MPLCONFIGDIR": str(home), "XDG_CACHE_HOME": str(home)}
    way = _as_other_user(env)
    if way is None:
        shutil.rmtree(base, ignore_errors=True)
        pytest.skip("running as root, and no unprivileged user can start this checkout's interpreter")
    yield base, dict(env=env, **way)
    for p in [base, *base.rglob("*")]:
        if p.is_dir() and not p.is_symlink():
            p.chmod(p.stat().st_mode | stat.S_IWUSR | stat.S_IXUSR)
    shutil.rmtree(base, ignore_errors=True)


def _read_only(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o555)
    return folder


@pytest.mark.parametrize("setting", ["paths.output_dir", "paths.cache_dir"])
def test_cli_read_only_folder_is_one_line_naming_the_setting(other_user, tiny, setting):
    base, as_user = other_user
    folder = _read_only(base / ("out" if setting == "paths.output_dir" else "cache"))
    if setting == "paths.cache_dir":
        _read_only(base / "out").chmod(0o777)  # only the cache is read-only
    out = _run("ulrzoo", *_pp(tiny, base), **as_user)
    assert out.returncode == 1
    env_var = {"paths.output_dir": "ULRZOO_OUTPUT", "paths.cache_dir": "ULRZOO_CACHE"}[setting]
    assert _error_lines(out.stderr) == [
        f"error: cannot write to {folder} ({setting}): permission denied; make it writable, or move it with "
        f"{setting}=DIR (or ${env_var})"]


def test_cli_read_only_output_of_a_sweep_is_one_line(other_user, tiny):
    """A multirun's `a,b` values do not compose as one config: the folders are checked on their own."""
    base, as_user = other_user
    folder = _read_only(base / "out")
    out = _run("ulrzoo", "-m", *_pp(tiny, base), "seed=0,1", **as_user)
    assert out.returncode == 1
    assert _error_lines(out.stderr) == [
        f"error: cannot write to {folder} (paths.output_dir): permission denied; make it writable, or move it with "
        "paths.output_dir=DIR (or $ULRZOO_OUTPUT)"]


def test_cli_write_failing_in_the_cache_later_names_the_setting(other_user, tiny):
    """The folders are writable at the start, but the stage's lock file is not (made by another user)."""
    base, as_user = other_user
    overrides = _pp(tiny, base)
    for name in ("cache", "out"):
        (base / name).mkdir()
        (base / name).chmod(0o777)
    key = Plan.from_config(compose(overrides), overrides).stage_plans()["seg"].key
    lock = base / "cache" / f"hr_seg-{key}.lock"
    lock.touch()
    lock.chmod(0o444)
    out = _run("ulrzoo", *overrides, **as_user)
    assert out.returncode == 1
    assert _error_lines(out.stderr)[-1] == (
        f"error: cannot write to {base / 'cache'} (paths.cache_dir): permission denied on {lock}; make it writable, "
        "or move it with paths.cache_dir=DIR (or $ULRZOO_CACHE)")


# ---- the stage folder: validated before it exists, removed when it holds nothing to resume --------------------

def _failing_train(checkpoint: bool):
    def train(cfg, stage_dir: Path, overrides=()) -> dict:
        stage_dir.mkdir(parents=True)
        (stage_dir / "config.yaml").write_text("{}")
        if checkpoint:
            (stage_dir / "checkpoints").mkdir()
            (stage_dir / "checkpoints" / "last.ckpt").write_bytes(b"resume from here")
        raise RuntimeError("training failed")
    return train


def test_stage_failing_before_a_checkpoint_is_removed_one_with_a_checkpoint_kept(tmp_path):
    cache = tmp_path / "cache"
    with pytest.raises(RuntimeError, match="training failed"):
        ensure_stage("hr_seg", ["+seg=deeplab"], cache, train=_failing_train(checkpoint=False))
    assert _stage_folders(cache) == []
    with pytest.raises(RuntimeError, match="training failed"):
        ensure_stage("hr_seg", ["+seg=deeplab"], cache, train=_failing_train(checkpoint=True))
    (kept,) = _stage_folders(cache)
    assert (cache / kept / "checkpoints" / "last.ckpt").read_bytes() == b"resume from here"


def test_stage_config_is_validated_before_its_folder_is_made(tmp_path):
    def never(cfg, stage_dir, overrides=()):
        raise AssertionError("must not train")

    with pytest.raises(ConfigError, match=r"^optim\.lr=-1: must be a number > 0"):
        ensure_stage("hr_seg", ["+seg=deeplab", "optim.lr=-1"], tmp_path / "cache", train=never)
    assert not (tmp_path / "cache").exists()
