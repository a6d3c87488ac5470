"""Which overrides make up a run's identity: the one table every consumer reads.

- the run-folder name (``hydra.run.dir`` / ``hydra.sweep.subdir``, through the ``ulrzoo_tag`` resolver),
- the zoo's matching of a finished run to its entry (``ulrzoo.zoo.registry.run_identity``),
- what a stage inherits from the run that needs it, and what a stage run by name accepts (``ulrzoo.config.stages``),
- what ``eval`` refuses because it would change the model (``MODEL_ROOTS``),
- which keys of a part's config are framework metadata or pretrained-initialisation paths
  (``PART_META_KEYS``, ``PART_INIT_KEYS``: ``ulrzoo.inference.checkpoint.instantiate_part``).

Pure data and string functions: no torch, no Hydra, nothing of ulrzoo.
"""

from __future__ import annotations

# Spelled in the run-folder path itself (`runs/<pipeline>-<seg>/<scale>-seed<N>`), so not in its suffix.
FOLDER_KEYS = ("pipeline", "seg", "scale", "seed")

# Override keys left out of the run-folder suffix and of the identity a run is matched to the zoo by
# (`x.*` covers every key under x). Most never change what a run trains or how it scores; the trainer
# settings of EXECUTION_SETTINGS below do change its numbers, and are guarded by results.json instead.
NON_IDENTITY_KEYS = (
    "zoo", "sweep", "retrain", "stage.retrain", "grid_rows",
    "trainer", "trainer.devices", "trainer.accelerator", "trainer.precision", "trainer.enable_progress_bar",
    "logger", "logger.*", "paths.*", "weights.dir", "weights.search_caches",
    "data.num_workers", "data.eval_batch_size", "checkpoint.every_n_train_steps", "hydra.*", "hydra/launcher",
)

# Settings outside the run's identity that still change its numbers: the process count (the batch each
# optimiser step averages over, the training order of each rank) and the numeric precision. They stay out of
# the folder name (a DDP run of a zoo entry is that entry, a sweep's folders do not depend on the machine),
# so results.json records them as Lightning resolved them (its `execution`), and a run reuses or overwrites
# only a result made with the same ones (retrain=true replaces it on purpose). The accelerator is recorded
# too but not compared: CPU and GPU differ by floating-point rounding, as two GPU runs may.
# name in results.json["execution"] -> the settings that make it, for messages.
EXECUTION_SETTINGS = {"world_size": "trainer.devices × trainer.num_nodes", "precision": "trainer.precision"}

# Config roots a stage (hr_seg, sr_pretrain) takes from the run that needs it; everything else (pipeline,
# disc, afe, ...) is the run's own. The stage's cache key then picks what really matters (pipeline.key_parts).
STAGE_INHERITED_ROOTS = frozenset({
    "data", "degrade", "scale", "seed", "sr", "seg", "trainer", "paths", "logger", "num_classes", "ignore_index",
    "count_background", "optim", "checkpoint", "weights", "metrics"})

# Roots that define a trained model's networks and preprocessing: eval and predict take them from the
# model file and refuse overrides of them.
MODEL_ROOTS = frozenset({"pipeline", "seg", "scale", "degrade", "sr"})

# Keys of a part's config (sr, seg, disc, afe) that describe it to the framework, not constructor arguments.
PART_META_KEYS = ("name", "rgb_only", "unavailable", "in_size")
# Keys that point a part at its pretrained initialisation: irrelevant once trained weights load.
PART_INIT_KEYS = ("encoder_weights", "checkpoint", "weights")


def override_key(override: str) -> str:
    """`+a.b=c` -> `a.b` (prefixes +, ++, ~ dropped)."""
    return str(override).split("=", 1)[0].lstrip("+~")


def override_root(override: str) -> str:
    """`+a.b=c` -> `a`; a group path `hydra/launcher=x` -> `hydra`."""
    return override_key(override).split(".", 1)[0].split("/", 1)[0]


def _listed(key: str, table) -> bool:
    return any(key == k or (k.endswith(".*") and (key == k[:-2] or key.startswith(k[:-1]))) for k in table)


def is_non_identity(override: str) -> bool:
    """True for an override that never changes what a run trains or scores."""
    return _listed(override_key(override), NON_IDENTITY_KEYS)


def in_folder_name(override: str) -> bool:
    """Whether an override appears in the run-folder suffix."""
    return "=" in str(override) and override_key(override) not in FOLDER_KEYS and not is_non_identity(override)


def in_identity(override: str) -> bool:
    """Whether an override is part of the identity a run is matched to zoo entries by (scale and seed are
    not: an entry is the same method at any scale and seed)."""
    return "=" in str(override) and override_key(override) not in ("scale", "seed") and not is_non_identity(override)


def stage_run_accepts(override: str, stage: str, key_roots=frozenset()) -> bool:
    """A stage run by name (PP-384: `+pipeline=hr_seg`) takes the overrides its cache key covers and the
    non-identity ones; anything else would be silently ignored by the cache.

    ``key_roots``: the roots of the stage's own ``pipeline.key_parts`` (``pipeline``, and for sr_pretrain
    ``disc``, ``afe``). A stage run by name is the stage itself, so its own recipe's settings
    (`pipeline.weights.l1=1.0`) are in its key and are taken (``plan.stage_overrides(own_roots=...)``); a run
    that merely needs the stage keeps its `pipeline.*` for itself."""
    return override_key(override) == "pipeline" and str(override).split("=", 1)[1] == stage \
        or override_root(override) in STAGE_INHERITED_ROOTS or override_root(override) in key_roots \
        or is_non_identity(override)


def key_roots(key_parts) -> frozenset[str]:
    """The config roots of a stage's ``pipeline.key_parts`` (`scale.batch_size` -> `scale`)."""
    return frozenset(str(part).split(".", 1)[0] for part in key_parts)
