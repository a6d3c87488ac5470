"""Exact resume after a kill: what `checkpoints/last.ckpt` must hold and when it is written.

Lightning 2.6 alone does not resume exactly:

- ``ModelCheckpoint(save_last=True, monitor=...)`` writes ``last.ckpt`` only when it also writes a top-k file
  (at epoch end, ``last`` follows a top-k save at the same step), so after an epoch that did not improve
  the monitor, ``last.ckpt`` is older than the training. With ``every_n_train_steps`` set it moreover saves
  nothing at epoch end (its every_n_epochs becomes 0; the step saves it defers "until validation" are
  dropped when val_check_interval is 1.0) and ranks weights saved mid-epoch by the previous validation's
  score: before the first step multiple after epoch 0's validation there is no checkpoint at all.
- its checkpoints hold no RNG state (dropout masks differ after a resume);
- mid-epoch, it fast-forwards only loaders with ``state_dict``/``load_state_dict``; a plain DataLoader
  restarts the epoch's order from its first batch (see :class:`ulrzoo.data.datamodule.ResumableLoader`).

Here: :class:`LastCheckpoint` writes ``last.ckpt`` at the end of every epoch (after validation and after the
best-model callback has ranked it) and every N optimizer steps, independent of any monitor;
:class:`RNGState` stores the torch / CUDA / numpy / python RNG states in every checkpoint and puts them back
just before the first training batch after a resume. :func:`checkpoint_callbacks` builds the set.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint


class LastCheckpoint(ModelCheckpoint):
    """``<dirpath>/last.ckpt`` (full training state) at every epoch end and every ``every_n_train_steps`` steps.

    A ModelCheckpoint (monitor-free, no top-k files) so Lightning orders it after the other checkpoint
    callbacks (pass it after the best-model one: the state it saves then includes that epoch's ranking) and
    finds it for ``fit(ckpt_path="last")``. Writes go through the trainer's CheckpointIO (atomic in ulrzoo).
    """

    def __init__(self, dirpath: str | Path, every_n_train_steps: int | None = None) -> None:
        n = 0 if every_n_train_steps is None else every_n_train_steps
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"LastCheckpoint: every_n_train_steps must be a non-negative int or None "
                             f"(checkpoint.every_n_train_steps in the config), got {every_n_train_steps!r}")
        super().__init__(dirpath=str(dirpath), monitor=None, save_top_k=0, save_last=True,
                         every_n_train_steps=n or None, enable_version_counter=False)
        self.every_n = n

    def _fitting(self, trainer) -> bool:
        from lightning.pytorch.trainer.states import TrainerFn

        return trainer.state.fn == TrainerFn.FITTING and not trainer.sanity_checking and not trainer.fast_dev_run

    def _save(self, trainer) -> None:
        self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if not self.every_n or step % self.every_n or step == self._last_global_step_saved or not self._fitting(trainer):
            return
        if trainer.fit_loop.epoch_loop.batch_progress.is_last_batch:
            return  # the epoch-end save follows; a save before validation would resume past it, unvalidated
        self._save(trainer)

    def on_validation_end(self, trainer, pl_module) -> None:
        if self._fitting(trainer):  # end of epoch (or a mid-epoch validation): always, whatever the monitor did
            self._save(trainer)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        # epochs that ran no validation (none configured, or check_val_every_n_epoch > 1) end here
        if self._fitting(trainer) and self._last_global_step_saved != trainer.global_step:
            self._save(trainer)


def _rng_states() -> dict[str, Any]:
    """Every RNG a training step may draw from, as tensors and plain types (loadable with weights_only=True)."""
    np_state = np.random.get_state(legacy=False)
    version, words, gauss = random.getstate()
    states = {
        "torch": torch.get_rng_state(),
        "numpy": {"bit_generator": np_state["bit_generator"],
                  "key": torch.from_numpy(np_state["state"]["key"].astype(np.int64)),
                  "pos": int(np_state["state"]["pos"]), "has_gauss": int(np_state["has_gauss"]),
                  "gauss": float(np_state["gauss"])},
        "python": {"version": version, "words": list(words), "gauss": gauss},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def _set_rng_states(states: dict[str, Any]) -> None:
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state({"bit_generator": n["bit_generator"],
                         "state": {"key": n["key"].numpy().astype(np.uint32), "pos": n["pos"]},
                         "has_gauss": n["has_gauss"], "gauss": n["gauss"]})
    p = states["python"]
    random.setstate((p["version"], tuple(p["words"]), p["gauss"]))
    if "cuda" in states and torch.cuda.is_available():
        cuda = states["cuda"]
        if len(cuda) != torch.cuda.device_count():
            raise RuntimeError(f"RNGState: the checkpoint holds the CUDA RNG of {len(cuda)} devices, this process "
                               f"sees {torch.cuda.device_count()}; resume with the same CUDA_VISIBLE_DEVICES")
        torch.cuda.set_rng_state_all(cuda)


class RNGState(Callback):
    """Saves the RNG states with every checkpoint; after a resume, restores them right before the first
    training batch, so nothing the resumed start-up draws (loader set-up, hooks) shifts the stream that
    dropout and other training-time randomness read. Restores rank 0's states on every rank (DDP ranks share
    the seed; per-rank streams are not kept)."""

    def __init__(self) -> None:
        self._pending: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        return _rng_states()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        missing = {"torch", "numpy", "python"} - set(state_dict)
        if missing:
            raise KeyError(f"RNGState: the checkpoint's RNG state lacks {sorted(missing)}; it was not written by "
                           "ulrzoo.train.resume.RNGState (delete checkpoints/last.ckpt to train from the start)")
        self._pending = state_dict

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._pending is not None:
            _set_rng_states(self._pending)
            self._pending = None


def checkpoint_callbacks(dirpath: str | Path, monitor: str | None, mode: str = "max",
                         every_n_train_steps: int | None = None) -> tuple[ModelCheckpoint, list[Callback]]:
    """(the best-model callback, every checkpoint callback in the order the Trainer must get them).

    The best-model callback ranks at the end of each validation only (Lightning 2.6 with
    ``every_n_train_steps`` and a validation monitor ranks mid-epoch weights by the previous validation's
    score, and never saves at epoch end) and overwrites ``best.ckpt`` (no ``best-v1``: a resumed run
    re-ranks the same file); ``last.ckpt`` is the LastCheckpoint's alone.
    """
    # save_on_train_epoch_end=False: rank in on_validation_end, just before LastCheckpoint saves there (by
    # default it would rank at train-epoch end, after last.ckpt, which would then resume without that ranking)
    best = ModelCheckpoint(dirpath=str(dirpath), filename="best", monitor=monitor, mode=mode, save_top_k=1,
                           save_last=False, enable_version_counter=False, save_on_train_epoch_end=False)
    return best, [best, LastCheckpoint(dirpath, every_n_train_steps), RNGState()]
