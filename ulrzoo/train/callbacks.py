"""Trainer plumbing: atomic, weights-only checkpoints, a progress bar that says what is training, and the
qualitative grid / test samples (captured here, not in the module)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, TQDMProgressBar
from lightning.pytorch.plugins.io import TorchCheckpointIO
from PIL import Image

from ulrzoo.core.io import atomic_torch_save, atomic_write_bytes, safe_torch_load
from ulrzoo.core.viz import qualitative_grid


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints go to a temp file and are renamed into place (a kill -9 never leaves a torn last.ckpt),
    and load with weights_only=True."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        atomic_torch_save(Path(path), checkpoint)

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict[str, Any]:
        return safe_torch_load(path, map_location=map_location or "cpu")


class LabelledProgressBar(TQDMProgressBar):
    """The usual progress bar, its description naming the run or stage ("stage hr_seg · epoch 2/4")."""

    def __init__(self, label: str, refresh_rate: int = 1) -> None:
        super().__init__(refresh_rate=refresh_rate)
        self.label = label

    def on_train_epoch_start(self, trainer, *args, **kwargs) -> None:
        super().on_train_epoch_start(trainer, *args, **kwargs)
        if self.train_progress_bar is not None:
            self.train_progress_bar.set_description(f"{self.label} · epoch {trainer.current_epoch + 1}/{trainer.max_epochs}")


class SampleGrid(Callback):
    """Captures the first images of each validation and of the test pass, from what the module's steps
    return (``{"sr", "pred"}``) and the batch: the qualitative grid, sent to wandb / TensorBoard after each
    validation when ``log_images``, and the test samples a run writes (``save``: qualitative.png and
    samples.npz, the report's grid)."""

    def __init__(self, rows: int = 4, ignore_index: int = 255, log_images: bool = False) -> None:
        self.rows, self.ignore_index, self.log_images = int(rows), int(ignore_index), bool(log_images)
        self._kept: dict | None = None
        self.last_grid: np.ndarray | None = None
        self.last_samples: dict | None = None   # the tensors behind the test grid (lr, sr, pred, gt, names)

    def _keep(self, outputs, batch: dict) -> None:
        have = 0 if self._kept is None else self._kept["lr"].shape[0]
        if have >= self.rows or not outputs or outputs.get("pred") is None:
            return
        n = self.rows - have
        take = {"lr": batch["lr"], "sr": outputs["sr"].clamp(0, 1), "pred": outputs["pred"], "gt": batch["label"]}
        take = {k: v[:n].detach().cpu() for k, v in take.items()}
        names = list(batch.get("name", [f"#{have + i}" for i in range(len(take["lr"]))]))[:n]
        if self._kept is None:
            self._kept = {**take, "names": names}
        else:
            self._kept = {k: self._kept[k] + names if k == "names" else torch.cat([self._kept[k], take[k]])
                          for k in self._kept}

    def _render(self, title: str) -> np.ndarray | None:
        kept, self._kept = self._kept, None
        if kept is None:
            return None
        self.last_samples = kept
        return qualitative_grid(kept["lr"], kept["sr"], kept["pred"], kept["gt"], max_rows=self.rows,
                                ignore_index=self.ignore_index, title=title)

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if batch_idx == 0 and trainer.is_global_zero and not trainer.sanity_checking:
            self._keep(outputs, batch)

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        grid = self._render(f"{pl_module.recipe.name} · epoch {trainer.current_epoch}")
        if grid is None or not self.log_images or not trainer.is_global_zero:
            return
        self.last_grid = grid
        for logger in trainer.loggers:
            if callable(getattr(logger, "log_image", None)):  # wandb
                logger.log_image(key="val/qualitative", images=[grid], step=trainer.global_step)
            elif callable(getattr(logger.experiment, "add_image", None)):  # TensorBoard
                logger.experiment.add_image("val/qualitative", grid, trainer.global_step, dataformats="HWC")

    def on_test_epoch_start(self, trainer, pl_module) -> None:
        self._kept, self.last_samples, self.last_grid = None, None, None

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._keep(outputs, batch)

    def on_test_epoch_end(self, trainer, pl_module) -> None:
        self.last_grid = self._render(f"{pl_module.recipe.name} · test")

    def save(self, run_dir: Path, with_sr: bool) -> tuple[str | None, str | None]:
        """Write the test grid (qualitative.png) and samples (samples.npz: names, lr, sr, pred, label as uint8;
        ``sr`` left out when the pipeline has no SR step) atomically; returns their paths (None: nothing)."""
        grid_path = samples_path = None
        if self.last_grid is not None:
            buf = io.BytesIO()
            Image.fromarray(self.last_grid).save(buf, format="PNG")
            grid_path = str(atomic_write_bytes(Path(run_dir) / "qualitative.png", buf.getvalue()))
        if self.last_samples is not None:
            s = self.last_samples

            def u8(image: torch.Tensor):
                return (image.float().clamp(0, 1) * 255).round().to(torch.uint8).numpy()

            arrays = {"names": np.asarray(s["names"], dtype=str), "lr": u8(s["lr"]),
                      "pred": s["pred"].to(torch.uint8).numpy(), "label": s["gt"].clamp(0, 255).to(torch.uint8).numpy()}
            if with_sr:
                arrays["sr"] = u8(s["sr"])
            buf = io.BytesIO()
            np.savez_compressed(buf, **arrays)
            samples_path = str(atomic_write_bytes(Path(run_dir) / "samples.npz", buf.getvalue()))
        return grid_path, samples_path
