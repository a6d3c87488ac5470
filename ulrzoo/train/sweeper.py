"""Sweeps over the baseline zoo: each job is one zoo entry's overrides, `zoo=NAME`, then the command line's.

`python -m ulrzoo -m +sweep=table3 seed=0,1,2` runs every entry the sweep file lists (`hydra.sweeper.entries`)
times the command line's own sweeps (here three seeds), through whatever launcher is configured (basic =
sequential, joblib, submitit). Hydra instantiates sweepers only from the `hydra_plugins` namespace, so the
configs name `hydra_plugins.ulrzoo_plugins.ZooSweeper`, a subclass of the `ZooSweeper` defined here.
"""

from __future__ import annotations

import logging
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobStatus
from hydra.errors import HydraException
from omegaconf import DictConfig, ListConfig, OmegaConf

from ulrzoo.zoo.registry import ZooEntry, ZooError, get_entry, load_zoo, run_identity

ENTRY_KEY = "zoo"                         # the config key that records which zoo entry a run is

log = logging.getLogger(__name__)


class DDPInSweepError(HydraException):
    """A sweep job asks for several devices: DDP jobs run one at a time, outside a multirun."""


def _split_key(override: str) -> tuple[str, str]:
    """('+', 'seg') for '+seg=sam': the override's prefix (+, ++, ~) and its bare key."""
    key = override.split("=", 1)[0]
    bare = key.lstrip("+~")
    return key[: len(key) - len(bare)], bare


def entry_overrides(entry: ZooEntry, user_overrides: Sequence[str] = ()) -> list[str]:
    """The overrides of one run of ``entry``: its own, then ``zoo=NAME``, then the user's.

    A user override of a key the entry sets replaces the entry's in place (the user wins); `seg=sam` on an
    entry that appends `+seg=deeplab` becomes `+seg=sam`, since the group is not in the defaults list.
    """
    user = [str(o) for o in user_overrides]
    by_key = {_split_key(o)[1]: o for o in user}   # the last one of a key wins, as on Hydra's command line
    replaced: set[str] = set()
    merged = []
    for item in [*entry.overrides, f"{ENTRY_KEY}={entry.name}"]:
        prefix, bare = _split_key(item)
        if bare not in by_key:
            merged.append(item)
            continue
        mine = by_key[bare]
        if prefix == "+" and not _split_key(mine)[0]:
            mine = "+" + mine
        merged.append(mine)
        replaced.add(bare)
    return merged + [o for o in user if _split_key(o)[1] not in replaced]


def expand_jobs(entries: Sequence[str], arguments: Sequence[str] = (), zoo: dict[str, ZooEntry] | None = None,
                parser: OverridesParser | None = None) -> list[list[str]]:
    """The sweep's jobs, entries outermost: each entry's overrides x the grid of the command line's sweeps.

    ``arguments`` are Hydra overrides and may be sweeps themselves (`seed=0,1,2`, `optim.lr=1e-4,3e-4`).
    """
    names = list(entries or [])
    if not names:
        raise ZooError("the zoo sweeper has no entries: use +sweep=NAME (a file in sweeps/sweep/) or set "
                       "hydra.sweeper.entries=[NAME,...]; `ulrzoo zoo list` shows the names")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ZooError(f"hydra.sweeper.entries lists {repeated} more than once")
    zoo = load_zoo() if zoo is None else zoo
    parser = parser or OverridesParser.create()
    jobs: list[list[str]] = []
    for name in names:
        merged = entry_overrides(get_entry(name, zoo), arguments)
        jobs += BasicSweeper.split_arguments(parser.parse_overrides(merged), None)[0]
    return jobs


def device_count(trainer: Any) -> int | None:
    """How many devices `trainer.devices` asks for; None when it depends on the machine ('auto' off CPU, -1)."""
    devices = trainer.get("devices", 1) if trainer is not None else 1
    if isinstance(devices, (list, tuple, ListConfig)):
        return len(devices)
    text = str(devices).strip()
    if text == "auto":
        return 1 if str(trainer.get("accelerator", "")) == "cpu" else None
    if "," in text:  # Lightning's "0,1" device list
        return len([d for d in text.split(",") if d.strip()])
    try:
        count = int(text)
    except ValueError:
        return None
    return None if count < 0 else count


def refuse_ddp(cfg: DictConfig, overrides: Sequence[str]) -> None:
    """Raise DDPInSweepError when a sweep job would run DDP (several devices in one job)."""
    trainer = cfg.get("trainer")
    count = device_count(trainer)
    if count is not None and count <= 1:
        return
    devices = None if trainer is None else trainer.get("devices")
    raise DDPInSweepError(
        f"sweep job [{' '.join(overrides)}] has trainer.devices={devices}: a DDP job is not run inside a "
        "multirun (it would start its own processes in every job). Sweep with trainer.devices=1, or run the "
        "DDP job alone in single-run mode: ulrzoo zoo run NAME trainer=gpu trainer.devices=N")


def job_extra(zoo_name: str | None, task_overrides: Any) -> str:
    """The overrides that change a job beyond its zoo entry (identity keys only), sorted and comma-joined.

    The resolver `ulrzoo_zoo_extra` behind the sweep job folders: `<entry>-<scale>-seed<seed>[/<extra>]`.
    """
    overrides = [str(o) for o in (task_overrides or [])]
    base = get_entry(str(zoo_name)).identity if zoo_name else frozenset()
    return ",".join(sorted(run_identity(overrides) - base))


if not OmegaConf.has_resolver("ulrzoo_zoo_extra"):
    OmegaConf.register_new_resolver("ulrzoo_zoo_extra", job_extra)


class PrivacyStepError(HydraException):
    """A privacy step after the sweep's jobs (an attack or the evaluation) failed; its command is named."""


def job_folder(result: Any) -> Path:
    """A finished job's run folder: ``run.dir`` of the results it returned, else Hydra's working dir."""
    value = getattr(result, "_return_value", None)
    if isinstance(value, dict) and isinstance(value.get("run"), dict) and value["run"].get("dir"):
        return Path(value["run"]["dir"])
    return Path(result.working_dir)


def privacy_commands(privacy: Any, run_dirs: Sequence[Path], sweep_dir: Path) -> list[list[str]]:
    """The steps after a privacy sweep's training jobs: one attacker per LR size (``ulrzoo attack train``),
    then one evaluation of every job's SR output and every attacker
    (``ulrzoo privacy ckpt=... attack=...``) into ``<sweep dir>/privacy``."""
    py = [sys.executable, "-m", "ulrzoo"]   # the subcommands, from this environment's ulrzoo
    attacks = [sweep_dir / f"attack-lr{int(size)}" for size in privacy.get("attack_lr_sizes") or []]
    cmds = [[*py, "attack", "train", f"data={privacy.get('attack_data', 'privacy_synthetic')}",
             f"lr_size={int(size)}", f"out={folder}", *map(str, privacy.get("attack_args") or [])]
            for size, folder in zip(privacy.get("attack_lr_sizes") or [], attacks)]
    cmds.append([*py, "privacy", f"data={privacy.get('data', 'privacy_synthetic')}",
                 f"evaluator={privacy.get('evaluator', 'ocr,face')}", *(f"ckpt={d}" for d in run_dirs),
                 *(f"attack={a}" for a in attacks), f"out={sweep_dir / 'privacy'}",
                 *map(str, privacy.get("eval_args") or [])])
    return cmds


class NavStepError(HydraException):
    """The navigation step after the sweep's jobs (the 40-trial protocol) failed; its command is named."""


def nav_command(nav: Any, run_dirs: Sequence[Path], sweep_dir: Path) -> list[str]:
    """The step after a navigation sweep's training jobs: the 40-trial protocol of every job's model (and of the
    ground-truth oracle) in one ``ulrzoo nav evaluate`` into ``<sweep dir>/nav``."""
    return [sys.executable, "-m", "ulrzoo", "nav", "evaluate", *(f"ckpt={d}" for d in run_dirs),
            *(["ckpt=oracle"] if nav.get("oracle", True) else []), f"out={sweep_dir / 'nav'}",
            *map(str, nav.get("eval_args") or [])]


def stop(message: str, status: int) -> None:
    """End the sweep with one line on stderr: Hydra would print a traceback for any exception raised here
    (SystemExit passes through its error report)."""
    print(message, file=sys.stderr, flush=True)
    raise SystemExit(status)


def check_jobs(results: Sequence[Any]) -> None:
    """Stop after a batch with failed jobs. A job that ended in a config error (or a stopped training)
    printed its one line already: the sweep then ends with one more line naming those jobs (exit 2 when
    they are all config errors, else 1). Any other failure re-raises, with its traceback."""
    from ulrzoo.core.errors import ConfigError  # the job's one-line kinds (ulrzoo.cli.train)
    from ulrzoo.train.losses import NonFiniteLossError

    failed = [r for r in results if r.status == JobStatus.FAILED]
    for result in failed:
        if not isinstance(result._return_value, (ConfigError, NonFiniteLossError)):
            _ = result.return_value  # re-raises the job's exception
    if failed:
        jobs = "; ".join(f"[{' '.join(r.overrides)}]" for r in failed)
        config = all(isinstance(r._return_value, ConfigError) for r in failed)
        stop(f"error: {len(failed)} of {len(results)} sweep jobs failed (each job's error is above): {jobs}",
             2 if config else 1)


class ZooSweeper(BasicSweeper):
    """Runs zoo entries: jobs = entries x the command line's grid, launched by the configured launcher.

    With ``privacy`` set (sweeps/sweep/privacy.yaml), the jobs are followed by the privacy steps of
    :func:`privacy_commands`, each a subprocess (they are not Hydra jobs of this app: other CLIs, and the
    evaluation needs every job's model at once); an attacker whose ``weights.pt`` exists is reused. With
    ``nav`` set (sweeps/sweep/nav.yaml), by :func:`nav_command`: the navigation protocol of every job's model.
    """

    def __init__(self, entries: Sequence[str] | None = None, max_batch_size: int | None = None,
                 params: dict[str, str] | None = None, privacy: Any = None, nav: Any = None) -> None:
        super().__init__(max_batch_size=max_batch_size, params=params)
        self.entries = [str(e) for e in (entries or [])]
        self.privacy, self.nav = privacy, nav

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        """Compose every job (as Hydra's basic sweeper does) and refuse DDP jobs."""
        assert self.hydra_context is not None and self.config is not None
        for overrides in batch:
            cfg = self.hydra_context.config_loader.load_sweep_config(self.config, list(overrides))
            refuse_ddp(cfg, overrides)

    def sweep(self, arguments: list[str]) -> Any:
        assert self.config is not None and self.launcher is not None and self.hydra_context is not None
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        try:
            jobs = expand_jobs(self.entries, [*self._parse_config(), *arguments], parser=parser)
            log.info(f"ZooSweeper: {len(self.entries)} entries -> {len(jobs)} jobs")
            tic = time.perf_counter()
            self.validate_batch_is_legal(jobs)  # every job, before any folder is made or any job starts
        except (ZooError, DDPInSweepError) as err:
            stop(f"config error: {err}", 2)
        log.debug(f"validated {len(jobs)} jobs in {time.perf_counter() - tic:.2f} s")
        self.overrides = list(self.split_overrides_to_chunks(jobs, self.max_batch_size))
        self.batch_index = 0

        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        returns = []
        initial_job_idx = 0
        while not self.is_done():
            batch = self.get_job_batch()
            results = self.launcher.launch(batch, initial_job_idx=initial_job_idx)
            check_jobs(results)
            initial_job_idx += len(batch)
            returns.append(results)
        try:
            if self.privacy:
                self.run_privacy([job_folder(r) for batch in returns for r in batch], sweep_dir)
            if self.nav:
                self.run_nav([job_folder(r) for batch in returns for r in batch], sweep_dir)
        except (PrivacyStepError, NavStepError) as err:   # the step's own messages are above
            stop(f"error: {err}", 1)
        return returns

    def run_nav(self, run_dirs: Sequence[Path], sweep_dir: Path) -> None:
        cmd = nav_command(self.nav, run_dirs, sweep_dir)
        log.info(f"nav sweep: {shlex.join(cmd[2:])}")
        if subprocess.call(cmd) != 0:
            raise NavStepError(f"nav sweep step failed: {shlex.join(cmd[2:])}; the runs are finished "
                               "(rerunning the sweep reuses them)")

    def run_privacy(self, run_dirs: Sequence[Path], sweep_dir: Path) -> None:
        for cmd in privacy_commands(self.privacy, run_dirs, sweep_dir):
            out = next((a.split("=", 1)[1] for a in cmd if a.startswith("out=")), None)
            if cmd[3] == "attack" and out and (Path(out) / "weights.pt").is_file():
                log.info(f"privacy sweep: reusing the attacker in {out}")
                continue
            log.info(f"privacy sweep: {shlex.join(cmd[2:])}")
            if subprocess.call(cmd) != 0:
                raise PrivacyStepError(f"privacy sweep step failed: {shlex.join(cmd[2:])}; the runs "
                                       f"are finished (rerunning the sweep reuses them)")
