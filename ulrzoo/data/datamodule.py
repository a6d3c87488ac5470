"""The LightningDataModule every pipeline trains and tests on.

It turns a dataset factory (a Hydra ``_partial_`` of SyntheticScenes, SUN RGB-D, a folder...)
into train/val/test loaders of ``{hr, lr, label, name}`` batches and computes the location
prior (the most frequent training class per pixel), the floor any ULR model must beat.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from ulrzoo.data.degrade import Degradation


def make_item(rgb: np.ndarray, label: np.ndarray, name: str, degradation: Degradation,
              depth: torch.Tensor | None = None) -> dict[str, Any]:
    """The sample every dataset returns: ``hr`` float (3,H,W) in [0,1], ``lr`` = degradation(hr), ``label``
    int64 (H,W), ``name``; with ``depth`` ((1,H,W) in [0,1], 16-bit), also ``depth_hr`` and ``depth_lr``
    (the same degradation: what a 16x16 depth sensor would deliver).

    rgb: (H,W,3) uint8; label: (H,W) integer class ids.
    """
    hr = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0)
    item = {"hr": hr, "lr": degradation(hr).float(), "label": torch.from_numpy(label.astype(np.int64)), "name": name}
    if depth is not None:
        item["depth_hr"] = depth
        item["depth_lr"] = degradation.depth(depth).float()
    return item


def _derived_seed(*words: int) -> int:
    """A 63-bit seed that is a pure function of ``words`` (SeedSequence mixing: (0, 1) and (1, 0) differ)."""
    return int(np.random.SeedSequence([w % 2**64 for w in words]).generate_state(1, np.uint64)[0] >> 1)


class EpochSampler(DistributedSampler):
    """The training order: a permutation that is a pure function of (seed, epoch), this rank's share of it,
    optionally starting ``start`` indices in (a resumed epoch skips the batches it already trained on).

    A DistributedSampler subclass so that Lightning under DDP keeps it instead of wrapping it (the wrapper
    would split an already-skipped stream between ranks). ``len`` is always the full epoch.
    """

    def __init__(self, dataset: Dataset, seed: int = 0, num_replicas: int = 1, rank: int = 0) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed, drop_last=False)
        self.start = 0
        self.epoch_given = False  # set_epoch was called since the last iteration began

    def set_epoch(self, epoch: int) -> None:
        super().set_epoch(int(epoch))
        self.epoch_given = True

    def order(self, epoch: int | None = None) -> list[int]:
        """This rank's indices of ``epoch`` (default: the current one), padded like DistributedSampler."""
        epoch = self.epoch if epoch is None else int(epoch)
        perm = np.random.default_rng(_derived_seed(self.seed, epoch)).permutation(len(self.dataset)).tolist()
        if perm and len(perm) < self.total_size:  # every rank gets num_samples: repeat the head, as torch does
            perm += (perm * (self.total_size // len(perm) + 1))[: self.total_size - len(perm)]
        return perm[self.rank:self.total_size:self.num_replicas]

    def __iter__(self):
        return iter(self.order()[self.start:])


class ResumableLoader(DataLoader):
    """The training DataLoader, stateful in Lightning's sense (``state_dict`` / ``load_state_dict``).

    Lightning 2.x does not fast-forward a plain DataLoader when it resumes mid-epoch: it restarts a fresh
    iterator and trains on its first batches. This loader records (epoch, batches handed out) and, after
    ``load_state_dict``, starts that epoch after the batches already trained on, so a resumed run sees the
    same batches as an uninterrupted one. Lightning calls ``sampler.set_epoch(e)`` before every epoch;
    outside Lightning, each new pass over the loader moves to the next epoch by itself.

    The real iterator is created at the first ``next``, i.e. after Lightning's ``set_epoch`` (Lightning
    calls ``iter`` before it when it resumes, which would fix worker prefetch to the wrong epoch). Its own
    generator, reseeded from (seed, epoch), draws the worker base seed: iterating never consumes the global
    torch RNG that the training steps (dropout) use.
    """

    def __init__(self, dataset: Dataset, batch_size: int, seed: int = 0, num_replicas: int = 1, rank: int = 0,
                 **kwargs: Any) -> None:
        sampler = EpochSampler(dataset, seed=seed, num_replicas=num_replicas, rank=rank)
        super().__init__(dataset, batch_size=batch_size, sampler=sampler, drop_last=False,
                         generator=torch.Generator(), **kwargs)
        self.seed = int(seed)
        self._iterated = False
        self._epoch = 0          # the epoch of the current (or last) pass
        self._handed_out = 0     # batches of that epoch handed out so far, skipped ones included
        self._resume: dict | None = None

    def __iter__(self):
        return self._pass()  # a generator: nothing below runs before the first next()

    def _pass(self):
        sampler: EpochSampler = self.sampler
        if self._iterated and not sampler.epoch_given:
            sampler.set_epoch(sampler.epoch + 1)
        sampler.epoch_given, self._iterated = False, True
        skip = 0
        if self._resume is not None and self._resume["epoch"] == sampler.epoch:
            skip = self._resume["batches"]
        self._resume = None
        sampler.start = skip * self.batch_size
        self.generator.manual_seed(_derived_seed(self.seed, sampler.epoch, 1))
        self._epoch, self._handed_out = sampler.epoch, skip
        for batch in super().__iter__():
            self._handed_out += 1
            yield batch

    def state_dict(self) -> dict[str, Any]:
        """The position: (epoch, batches of it handed out), and the settings the order depends on."""
        if self._resume is not None:  # loaded, not iterated yet
            epoch, batches = self._resume["epoch"], self._resume["batches"]
        elif self._iterated and self._epoch == self.sampler.epoch:
            epoch, batches = self._epoch, self._handed_out
        else:  # no pass of the sampler's epoch yet
            epoch, batches = self.sampler.epoch, 0
        return {"epoch": epoch, "batches": batches, "seed": self.seed, "batch_size": self.batch_size,
                "num_samples": len(self.dataset), "num_replicas": self.sampler.num_replicas}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        mine = self.state_dict()
        changed = {k: (state.get(k), mine[k]) for k in ("seed", "batch_size", "num_samples", "num_replicas")
                   if state.get(k) != mine[k]}
        if changed:
            detail = ", ".join(f"{k} {old} -> {new}" for k, (old, new) in changed.items())
            raise ValueError(f"ResumableLoader.load_state_dict: the checkpoint's training order was made with other "
                             f"data settings ({detail}, checkpoint -> this run); resume with the same data and "
                             "batch settings, or delete checkpoints/last.ckpt to start the training again")
        self._resume = {"epoch": int(state["epoch"]), "batches": int(state["batches"])}
        self.sampler.set_epoch(self._resume["epoch"])


class EvalShareSampler(DistributedSampler):
    """A DDP rank's share of an evaluation split: one contiguous block of it, in dataset order, unpadded.

    torch's DistributedSampler (which Lightning would put in otherwise) pads every share to the same length
    by repeating the first items, so under DDP some images were scored twice (68 for a 67-image split).
    Here the shares are disjoint and together hold every item once (block sizes differ by at most one,
    which is harmless in evaluation: no gradient all-reduce, the metric states are summed once, at compute).
    Contiguous blocks keep rank 0's first images those of a one-process run (the qualitative grid and
    samples.npz show the same images). A DistributedSampler subclass: Lightning keeps it as it is.
    """

    def __init__(self, dataset: Dataset, num_replicas: int, rank: int) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=False, drop_last=False)
        self.total_size = len(dataset)
        per, extra = divmod(self.total_size, num_replicas)
        self.first = rank * per + min(rank, extra)
        self.num_samples = per + (rank < extra)

    def __iter__(self):
        return iter(range(self.first, self.first + self.num_samples))

    def __len__(self) -> int:
        return self.num_samples


_STAGE_SPLITS: dict[str | None, tuple[str, ...]] = {
    "fit": ("train", "val"),
    "validate": ("val",),
    "test": ("test",),
    "predict": ("test",),
    None: ("train", "val", "test"),
}


class ULRDataModule(L.LightningDataModule):
    """Train/val/test loaders over datasets built by ``dataset(split=..., num=..., degradation=...)``.

    Args:
        dataset: factory called as ``dataset(split=name, num=n, degradation=degradation)``.
        splits: items per split, e.g. ``{"train": 900, "val": 67, "test": 67}``; a ``null`` size means
            "every item the dataset has for that split" (prepared caches, folders).
        degradation: the HR -> LR transform handed to every split.
        batch_size: training batch size.
        num_workers: loader worker processes (persistent when > 0).
        eval_batch_size: val/test batch size (defaults to ``batch_size``).
        num_classes: label space size; labels outside [0, num_classes) are ignored by the prior.
        pin_memory: pin host memory in the loaders (useful on GPU).
        seed: seed of the training shuffle (reproducible sample order across runs).
        depth: also load ``depth_hr`` / ``depth_lr`` (the dataset must support ``with_depth``).
        name: the data config's name (synthetic, sunrgbd, nyuv2, folder), for results and logs.
    """

    def __init__(self, dataset: Callable[..., Dataset], splits: dict[str, int], degradation: Degradation,
                 batch_size: int = 8, num_workers: int = 0, eval_batch_size: int | None = None,
                 num_classes: int = 14, pin_memory: bool = False, seed: int = 0, depth: bool = False,
                 name: str | None = None) -> None:
        super().__init__()
        if not callable(dataset):
            raise TypeError("ULRDataModule: dataset must be a callable factory (a Hydra _partial_), "
                            f"got {type(dataset).__name__}")
        splits = dict(splits)
        unknown = set(splits) - {"train", "val", "test"}
        if unknown:
            raise ValueError(f"ULRDataModule: unknown split names {sorted(unknown)}; use train, val, test")
        for split, n in splits.items():
            if n is not None and (int(n) != n or n < 0):
                raise ValueError(f"ULRDataModule: split {split!r} size must be a non-negative int or null "
                                 f"(all items), got {n!r}")
        if batch_size < 1 or (eval_batch_size is not None and eval_batch_size < 1):
            raise ValueError(f"ULRDataModule: batch sizes must be >= 1, got {batch_size}, {eval_batch_size}")
        if num_workers < 0:
            raise ValueError(f"ULRDataModule: num_workers must be >= 0, got {num_workers}")
        self.dataset_factory = dataset
        self.splits = {k: None if v is None else int(v) for k, v in splits.items()}
        self.degradation = degradation
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size) if eval_batch_size is not None else self.batch_size
        self.num_workers = int(num_workers)
        self.num_classes = int(num_classes)
        self.pin_memory = bool(pin_memory)
        self.seed = int(seed)
        self.depth = bool(depth)
        self.name = name
        self.datasets: dict[str, Dataset] = {}
        self._location_prior: torch.Tensor | None = None

    # --- datasets ----------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        """Build the configured datasets this stage needs (idempotent: built splits are kept)."""
        if stage not in _STAGE_SPLITS:
            raise ValueError(f"ULRDataModule.setup: unknown stage {stage!r}; expected one of {list(_STAGE_SPLITS)}")
        for name in _STAGE_SPLITS[stage]:
            if name in self.splits:
                self._build(name)

    def _build(self, name: str) -> Dataset:
        if name not in self.datasets:
            if name not in self.splits:
                raise KeyError(f"ULRDataModule: split {name!r} is not configured; splits are {self.splits}")
            extra = {"with_depth": True} if self.depth else {}  # only datasets that can give depth are asked for it
            self.datasets[name] = self.dataset_factory(split=name, num=self.splits[name], degradation=self.degradation,
                                                       **extra)
        return self.datasets[name]

    # --- loaders ----------------------------------------------------------------------
    def _world(self) -> tuple[int, int]:
        """(processes, this one's rank) of the attached Trainer; (1, 0) outside one."""
        trainer = getattr(self, "trainer", None)
        return (int(trainer.world_size), int(trainer.global_rank)) if trainer is not None else (1, 0)

    def _loader(self, name: str, batch_size: int, shuffle: bool, distributed: bool = True) -> DataLoader:
        ds = self._build(name)
        common = dict(num_workers=self.num_workers, persistent_workers=self.num_workers > 0, pin_memory=self.pin_memory)
        world, rank = self._world() if distributed else (1, 0)
        if shuffle:  # the training order: a function of (seed, epoch), resumable mid-epoch
            return ResumableLoader(ds, batch_size=batch_size, seed=self.seed, num_replicas=world, rank=rank, **common)
        sampler = None
        if world > 1:
            self.check_eval_shares(world, (name,))
            sampler = EvalShareSampler(ds, num_replicas=world, rank=rank)  # every image scored once under DDP
        # a generator of its own: an evaluation pass draws its worker seed from it, not from the training RNG
        return DataLoader(ds, batch_size=batch_size, shuffle=False, sampler=sampler, drop_last=False,
                          generator=torch.Generator().manual_seed(self.seed), **common)

    def check_eval_shares(self, world: int, splits: tuple[str, ...] = ("val", "test")) -> None:
        """Raise ValueError when an evaluation split has fewer images than processes: a rank without a batch
        skips the epoch's hooks, and the others would wait for its metrics forever."""
        for name in splits:
            if name in self.splits and world > 1 and len(self._build(name)) < world:
                n = len(self._build(name))
                raise ValueError(f"the {name} split has {n} images but the trainer runs {world} processes, and "
                                 f"each needs at least one: use trainer.devices<={max(n, 1)} or a larger split "
                                 f"(data.splits.{name})")

    def train_dataloader(self) -> DataLoader:
        """The training loader (a :class:`ResumableLoader`: its order and position come back on resume)."""
        return self._loader("train", self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        """The validation loader; under DDP this rank's unpadded share (:class:`EvalShareSampler`)."""
        return self._loader("val", self.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        """The test loader; under DDP this rank's unpadded share (:class:`EvalShareSampler`)."""
        return self._loader("test", self.eval_batch_size, shuffle=False)

    def whole_split_dataloader(self, name: str = "test") -> DataLoader:
        """Every item of a split, in order, in this process, whatever the Trainer's processes (the location
        prior, the efficiency probe: work done outside the Trainer's distributed loops)."""
        return self._loader(name, self.eval_batch_size, shuffle=False, distributed=False)

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()

    # --- summaries ------------------------------------------------------------------------
    def _first_dataset(self) -> Dataset:
        for name in ("train", "val", "test"):
            if name in self.splits and self.splits[name] != 0 and len(self._build(name)) > 0:
                return self._build(name)
        raise RuntimeError(f"ULRDataModule: every split is empty ({self.splits}); nothing to read sizes from")

    @property
    def hr_size(self) -> tuple[int, int]:
        """(H, W) of the label maps (and HR images)."""
        label = self._first_dataset()[0]["label"]
        return int(label.shape[-2]), int(label.shape[-1])

    def location_prior(self) -> torch.Tensor:
        """(H,W) int64: the most frequent training class at each pixel (ties -> lowest class id).

        Counted over the whole train split once, then cached on the instance.
        """
        if self._location_prior is None:
            ds = self._build("train")
            if len(ds) == 0:
                raise RuntimeError("ULRDataModule.location_prior: the train split is empty")
            counts = None
            for i in range(len(ds)):
                label = np.asarray(ds[i]["label"], dtype=np.int64)
                if counts is None:
                    hw = label.shape
                    counts = np.zeros((self.num_classes, label.size), dtype=np.int64)
                    pixel = np.arange(label.size)
                elif label.shape != hw:
                    raise ValueError(f"location_prior: train label {i} has shape {label.shape}, expected {hw}; "
                                     "the prior needs equal-sized label maps")
                flat = label.ravel()
                valid = (flat >= 0) & (flat < self.num_classes)
                counts += np.bincount(flat[valid] * flat.size + pixel[valid],
                                      minlength=self.num_classes * flat.size).reshape(self.num_classes, -1)
            self._location_prior = torch.from_numpy(counts.argmax(axis=0).reshape(hw))  # argmax: first max
        return self._location_prior

    def describe(self) -> dict[str, Any]:
        """Split sizes, image sizes and degradation, e.g. for logs and results.json."""
        return {
            "name": self.name,
            "splits": {name: len(self._build(name)) for name in self.splits},
            "hr_size": list(self.hr_size),
            "lr_size": getattr(self.degradation, "lr_size", None),
            "degradation": repr(self.degradation),
            "batch_size": self.batch_size,
            "eval_batch_size": self.eval_batch_size,
            "num_classes": self.num_classes,
        }
