"""Exact resume: a training killed (SIGKILL) at a random step and rerun ends with the same weights and test
metrics as an uninterrupted one (CPU, deterministic algorithms).

The slow test runs `python -m ulrzoo +pipeline=hr_seg +seg=deeplab` in subprocesses through this file's
`__main__` (a driver that adds a step marker and, while run.py does not build them itself, the resume
callbacks of ulrzoo.train.resume). The fast tests check the pieces in-process against an uninterrupted run.
"""

from __future__ import annotations

import functools
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from ulrzoo.data.datamodule import EpochSampler, ResumableLoader, ULRDataModule
from ulrzoo.train.resume import LastCheckpoint, RNGState, checkpoint_callbacks

REPO = next(d for d in Path(__file__).resolve().parents if (d / "ulrzoo" / "__init__.py").is_file())  # wherever tests/ nests it


# --------------------------------------------------------------------------------------------------------------
# the loader: order a function of (seed, epoch), position restored
# --------------------------------------------------------------------------------------------------------------
class _Items(torch.utils.data.Dataset):
    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> int:
        return i


def _flat(batches) -> list[int]:
    return [int(i) for b in batches for i in b]


def test_each_epoch_is_a_fresh_permutation_fixed_by_seed_and_epoch():
    a = ResumableLoader(_Items(23), batch_size=4, seed=3)
    epochs = [_flat(a) for _ in range(3)]  # outside Lightning every pass is the next epoch
    for order in epochs:
        assert sorted(order) == list(range(23))
    assert len({tuple(o) for o in epochs}) == 3
    b = ResumableLoader(_Items(23), batch_size=4, seed=3)
    b.sampler.set_epoch(2)  # jumping to an epoch gives that epoch's order, whatever came before
    assert _flat(b) == epochs[2]
    assert _flat(ResumableLoader(_Items(23), batch_size=4, seed=4)) != epochs[0]
    assert len(a) == 6  # ceil(23 / 4), drop_last=False


def test_resumed_pass_continues_after_the_batches_already_seen():
    full = ResumableLoader(_Items(30), batch_size=4, seed=1)
    full.sampler.set_epoch(5)
    reference = [b.tolist() for b in full]
    for k in (0, 3, len(reference)):
        first = ResumableLoader(_Items(30), batch_size=4, seed=1)
        first.sampler.set_epoch(5)
        it = iter(first)
        seen = [next(it).tolist() for _ in range(k)]
        state = first.state_dict()
        assert state["epoch"] == 5 and state["batches"] == k
        resumed = ResumableLoader(_Items(30), batch_size=4, seed=1)
        resumed.load_state_dict(state)
        resumed.sampler.set_epoch(5)  # what Lightning does before the resumed epoch
        rest = [b.tolist() for b in resumed]
        assert seen + rest == reference
        assert len(resumed) == len(reference)  # Lightning counts the epoch's batches from the full length
        # a second kill inside the resumed epoch records the absolute position
        assert resumed.state_dict()["batches"] == len(reference)
        resumed.sampler.set_epoch(6)  # the next epoch starts from its first batch
        nxt = ResumableLoader(_Items(30), batch_size=4, seed=1)
        nxt.sampler.set_epoch(6)
        assert [b.tolist() for b in resumed] == [b.tolist() for b in nxt]


def test_resume_state_is_ignored_for_another_epoch_and_checked_for_settings():
    first = ResumableLoader(_Items(12), batch_size=3, seed=0)
    it = iter(first)
    next(it)
    state = first.state_dict()
    resumed = ResumableLoader(_Items(12), batch_size=3, seed=0)
    resumed.load_state_dict(state)
    resumed.sampler.set_epoch(1)  # the checkpoint ended epoch 0: epoch 1 is whole
    fresh = ResumableLoader(_Items(12), batch_size=3, seed=0)
    fresh.sampler.set_epoch(1)
    assert _flat(resumed) == _flat(fresh)
    with pytest.raises(ValueError, match="batch_size 3 -> 4"):
        ResumableLoader(_Items(12), batch_size=4, seed=0).load_state_dict(state)
    with pytest.raises(ValueError, match="seed 0 -> 1"):
        ResumableLoader(_Items(12), batch_size=3, seed=1).load_state_dict(state)


def test_ranks_split_each_epoch_like_distributed_sampler():
    n, world = 10, 3
    ranks = [EpochSampler(_Items(n), seed=2, num_replicas=world, rank=r) for r in range(world)]
    reference = torch.utils.data.DistributedSampler(_Items(n), num_replicas=world, rank=0, shuffle=True)
    for s in ranks:
        s.set_epoch(4)
        assert len(list(s)) == len(s) == reference.num_samples  # padded to equal shares: 4 each
    together = [i for s in ranks for i in s]
    assert set(together) == set(range(n)) and len(together) == world * reference.num_samples


# --------------------------------------------------------------------------------------------------------------
# RNG states
# --------------------------------------------------------------------------------------------------------------
def test_rng_states_round_trip_through_a_weights_only_checkpoint(tmp_path):
    from ulrzoo.train.resume import _rng_states, _set_rng_states

    torch.manual_seed(5), np.random.seed(5), random.seed(5)
    np.random.normal()  # leaves a cached gaussian in numpy's state
    torch.save(_rng_states(), tmp_path / "rng.pt")
    expected = (torch.rand(4), np.random.rand(4), [random.random() for _ in range(4)], np.random.normal())
    torch.manual_seed(9), np.random.seed(9), random.seed(9)
    _set_rng_states(torch.load(tmp_path / "rng.pt", weights_only=True))
    got = (torch.rand(4), np.random.rand(4), [random.random() for _ in range(4)], np.random.normal())
    assert torch.equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])
    assert got[2] == expected[2] and got[3] == expected[3]


# --------------------------------------------------------------------------------------------------------------
# Lightning in-process: a crash mid-epoch, resumed from last.ckpt
# --------------------------------------------------------------------------------------------------------------
class _Net(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 4, 3, padding=1)
        self.drop = torch.nn.Dropout(0.5)  # draws from the global torch RNG at every training step

    def forward(self, x):
        return self.drop(self.conv(x))


def _module(score=None):
    import lightning as L

    class Module(L.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.net = _Net()

        def training_step(self, batch, batch_idx):
            return torch.nn.functional.cross_entropy(self.net(batch["hr"]), batch["label"].clamp_max(3))

        def validation_step(self, batch, batch_idx):
            pass

        def on_validation_epoch_end(self):  # a score that never improves after epoch 0 unless given
            self.log("val/score", float(score(self.current_epoch)) if score else -float(self.current_epoch))

        def configure_optimizers(self):
            return torch.optim.Adam(self.parameters(), lr=1e-2)

    return Module()


def _datamodule():
    from ulrzoo.data.degrade import Degradation
    from ulrzoo.data.synthetic import SyntheticScenes

    factory = functools.partial(SyntheticScenes, hr_size=16, seed=0)
    return ULRDataModule(factory, {"train": 40, "val": 2}, Degradation(4), batch_size=2, seed=0)


class _Crash(Exception):
    pass


class _CrashAt:
    def __new__(cls, step: int, hook: str = "on_train_batch_end"):
        import lightning as L

        def crash(self, trainer, *args):
            if trainer.global_step == step:
                raise _Crash(step)

        # a plain callback: runs before the checkpoint callbacks in a hook (on_train_batch_end: before that
        # step's save; on_train_epoch_end: after the saves made at the end of validation)
        return type("CrashAt", (L.Callback,), {hook: crash})()


def _fit(ckpt_dir: Path, exact: bool, crash_at: int | None = None, resume: bool = False,
         hook: str = "on_train_batch_end"):
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint

    L.seed_everything(0, verbose=False)
    module, dm = _module(score=lambda epoch: (0.1, 0.3, 0.2)[epoch]), _datamodule()  # the best epoch is 1
    if exact:
        _, callbacks = checkpoint_callbacks(ckpt_dir, "val/score", every_n_train_steps=2)
    else:  # Lightning's own: last.ckpt follows the top-k saves; a plain shuffled DataLoader
        callbacks = [ModelCheckpoint(dirpath=str(ckpt_dir), filename="best", monitor="val/score", mode="max",
                                     save_top_k=1, save_last=True, every_n_train_steps=2)]
        dm.train_dataloader = lambda: torch.utils.data.DataLoader(
            dm._build("train"), batch_size=2, shuffle=True, generator=torch.Generator().manual_seed(0))
    if crash_at is not None:
        callbacks.append(_CrashAt(crash_at, hook))
    trainer = L.Trainer(max_epochs=3, limit_train_batches=5, limit_val_batches=1, num_sanity_val_steps=0,
                        accelerator="cpu", deterministic=True, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, callbacks=callbacks)
    last = ckpt_dir / "last.ckpt"
    try:
        trainer.fit(module, datamodule=dm, ckpt_path=str(last) if resume else None)
    except _Crash:
        return None
    best = trainer.checkpoint_callback
    return {"final": {k: v.clone() for k, v in module.state_dict().items()}, "best_score": float(best.best_model_score),
            "best": torch.load(best.best_model_path, weights_only=True)["state_dict"]}


@pytest.mark.parametrize("crash_at, hook", [
    (3, "on_train_batch_end"),   # mid-epoch, a step after the last save (every 2 steps)
    (5, "on_train_batch_end"),   # the last batch of epoch 0, before its validation
    (10, "on_train_epoch_end"),  # epoch 1 (the best) validated and saved, the epoch not closed
    (12, "on_train_batch_end"),  # epoch 2
])
def test_crash_and_resume_matches_an_uninterrupted_fit(tmp_path, crash_at, hook):
    reference = _fit(tmp_path / "ref", exact=True)
    assert _fit(tmp_path / "run", exact=True, crash_at=crash_at, hook=hook) is None
    resumed = _fit(tmp_path / "run", exact=True, resume=True)
    assert resumed["best_score"] == reference["best_score"] == pytest.approx(0.3)
    for part in ("final", "best"):
        assert reference[part].keys() == resumed[part].keys()
        for k in reference[part]:
            assert torch.equal(reference[part][k], resumed[part][k]), (part, k)


def test_lightning_alone_does_not_resume_exactly(tmp_path):
    """The same crash with Lightning's ModelCheckpoint and a plain DataLoader ends with other weights: the
    test above would catch a regression to it."""
    reference = _fit(tmp_path / "ref", exact=False)
    assert _fit(tmp_path / "run", exact=False, crash_at=7) is None
    resumed = _fit(tmp_path / "run", exact=False, resume=True)
    assert not all(torch.equal(reference["final"][k], resumed["final"][k]) for k in reference["final"])


def test_last_checkpoint_follows_every_epoch_whatever_the_monitor(tmp_path):
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint

    def epochs_in_last(folder: str, callbacks) -> list[tuple[int, int]]:
        seen = []

        class Watch(L.Callback):  # after the epoch's validation (where last.ckpt is written), epochs 1..3
            def on_train_epoch_end(self, trainer, pl_module):
                if trainer.current_epoch:
                    ckpt = torch.load(tmp_path / folder / "last.ckpt", weights_only=True)
                    seen.append((ckpt["epoch"], ckpt["global_step"]))

        L.seed_everything(0, verbose=False)
        trainer = L.Trainer(max_epochs=4, limit_train_batches=2, limit_val_batches=1, num_sanity_val_steps=0,
                            logger=False, enable_progress_bar=False, enable_model_summary=False,
                            callbacks=[Watch(), *callbacks])
        trainer.fit(_module(), datamodule=_datamodule())  # the score peaks at epoch 0
        return seen

    best, callbacks = checkpoint_callbacks(tmp_path / "exact", "val/score")
    assert epochs_in_last("exact", callbacks) == [(1, 4), (2, 6), (3, 8)]
    assert Path(best.best_model_path).name == "best.ckpt" and float(best.best_model_score) == 0.0
    assert torch.load(tmp_path / "exact" / "best.ckpt", weights_only=True)["epoch"] == 0
    # Lightning 2.6's own save_last: written only beside a new top-k file, so it stays at epoch 0
    own = ModelCheckpoint(dirpath=str(tmp_path / "own"), filename="best", monitor="val/score", mode="max",
                          save_top_k=1, save_last=True)
    assert epochs_in_last("own", [own]) == [(0, 2), (0, 2), (0, 2)]


def test_last_checkpoint_rejects_a_bad_step_count(tmp_path):
    with pytest.raises(ValueError, match="checkpoint.every_n_train_steps"):
        LastCheckpoint(tmp_path, every_n_train_steps=-2)
    with pytest.raises(KeyError, match="RNG state lacks"):
        RNGState().load_state_dict({"torch": torch.get_rng_state()})


# --------------------------------------------------------------------------------------------------------------
# the real command, killed with SIGKILL
# --------------------------------------------------------------------------------------------------------------
def _overrides(root: Path) -> list[str]:
    return ["+pipeline=hr_seg", "+seg=deeplab", "scale.epochs.hr_seg=3", "scale.limit_train_batches=6",
            "scale.hr=32", "scale.batch_size=4", "scale.resnet_depth=18", "data.splits.train=48",
            "data.splits.val=4", "data.splits.test=8", "checkpoint.every_n_train_steps=2", "trainer.deterministic=true",
            f"paths.output_dir={root}/out", f"paths.cache_dir={root}/cache", f"paths.weights_dir={root}/weights",
            "weights.search_caches=false", "logger.wandb.enabled=false", "trainer.enable_progress_bar=false"]


def _launch(root: Path, marker: Path, mode: str = "exact") -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", "PYTHONHASHSEED": "0"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), mode, str(marker), *_overrides(root)],
                            cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _step(marker: Path) -> int:
    try:
        return int(marker.read_text() or -1)
    except (FileNotFoundError, ValueError):
        return -1


def run_killed(root: Path, kill_after: int, mode: str = "exact", timeout: float = 300) -> str:
    """Start the run, SIGKILL it once `kill_after` steps are done (it is then inside a later step, a save or
    a validation), rerun the same command to the end; returns the rerun's output."""
    root.mkdir(parents=True, exist_ok=True)
    marker = root / "step"
    proc = _launch(root, marker, mode)
    t0 = time.monotonic()
    while _step(marker) < kill_after:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before step {kill_after}:\n{proc.stdout.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"no step {kill_after} within {timeout}s")
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert not list((root / "cache").glob("*/results.json")), "the run finished before it was killed"
    return run_to_end(root, mode, timeout)


def run_to_end(root: Path, mode: str = "exact", timeout: float = 300) -> str:
    root.mkdir(parents=True, exist_ok=True)
    proc = _launch(root, root / "step", mode)
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out
    return out


def outcome(root: Path) -> tuple[dict, dict, dict]:
    (stage,) = (root / "cache").glob("hr_seg-*/")
    results = json.loads((stage / "results.json").read_text())
    last = torch.load(stage / "checkpoints" / "last.ckpt", weights_only=True)
    weights = torch.load(stage / "weights.pt", weights_only=True)
    return results, last, weights


@pytest.mark.slow
def test_sigkill_at_a_random_step_then_rerun_ends_like_an_uninterrupted_run(tmp_path):
    run_to_end(tmp_path / "ref")
    # of 18 steps (3 epochs x 6); last.ckpt every 2 steps and per epoch. Lightning runs checkpoint callbacks
    # last, so the marker of step k is written before step k's save: from step 3 on, step 2's save is on disk
    kill_after = random.Random().randint(3, 16)
    out = run_killed(tmp_path / "killed", kill_after)
    assert "resuming an interrupted training" in out, (f"killed after step {kill_after}", out)
    ref, killed = outcome(tmp_path / "ref"), outcome(tmp_path / "killed")
    why = f"killed after step {kill_after}"
    for key in ("mIoU", "mAcc", "pixel_acc"):
        assert killed[0]["test"][key] == pytest.approx(ref[0]["test"][key], abs=1e-6), (why, key)
    assert killed[0]["val"]["best"] == pytest.approx(ref[0]["val"]["best"], abs=1e-6), why
    assert killed[1]["global_step"] == ref[1]["global_step"] == 18
    _assert_same_tensors(ref[1]["state_dict"], killed[1]["state_dict"], f"{why}: last.ckpt")  # final weights
    _assert_same_tensors(ref[1]["optimizer_states"], killed[1]["optimizer_states"], f"{why}: Adam state")
    parts = lambda w: {k: v for k, v in w.items() if k not in ("format", "config", "run")}  # noqa: E731
    assert parts(ref[2]), "weights.pt holds no trained part"
    _assert_same_tensors(parts(ref[2]), parts(killed[2]), f"{why}: weights.pt (the best epoch's)")


def _assert_same_tensors(a, b, where: str) -> None:
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_same_tensors(a[k], b[k], f"{where}/{k}")


# --------------------------------------------------------------------------------------------------------------
# the subprocess driver
# --------------------------------------------------------------------------------------------------------------
def _install(mode: str, marker: Path) -> None:
    """Patch the Trainer the run builds: a marker of the steps done (for the parent to time its SIGKILL) and,
    in mode "exact" while run.py does not add them, the resume callbacks. Mode "lightning" is the behaviour
    before ulrzoo.train.resume: run.py's checkpointing and a plain shuffled DataLoader."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint

    class StepMarker(L.Callback):
        def on_train_batch_end(self, trainer, *args) -> None:
            tmp = marker.with_suffix(".tmp")
            tmp.write_text(str(trainer.global_step))
            os.replace(tmp, marker)

    init = L.Trainer.__init__

    def patched(self, *args, callbacks=None, **kwargs):
        callbacks = list(callbacks or [])
        if mode == "exact" and not any(isinstance(c, LastCheckpoint) for c in callbacks):
            for c in [c for c in callbacks if type(c) is ModelCheckpoint]:  # run.py's best + last callback
                every = c._every_n_train_steps or None  # made as ulrzoo.train.resume.checkpoint_callbacks makes it
                c.save_last, c._every_n_train_steps, c._every_n_epochs = False, 0, 1
                c._enable_version_counter, c._save_on_train_epoch_end = False, False
                callbacks += [LastCheckpoint(c.dirpath, every), RNGState()]
        init(self, *args, callbacks=callbacks + [StepMarker()], **kwargs)

    L.Trainer.__init__ = patched
    if mode == "lightning":
        def old_loader(dm, name, batch_size, shuffle):
            generator = torch.Generator().manual_seed(dm.seed) if shuffle else None
            return torch.utils.data.DataLoader(dm._build(name), batch_size=batch_size, shuffle=shuffle,
                                               generator=generator, num_workers=dm.num_workers)
        ULRDataModule._loader = old_loader


if __name__ == "__main__":
    mode, marker, overrides = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
    _install(mode, marker)
    from ulrzoo.cli.train import cli, register_plugins

    sys.argv = ["ulrzoo", *overrides]
    register_plugins()
    cli()
