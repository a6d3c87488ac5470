"""The plan of a run, computed once from the resolved config and read by everything that decides.

A ``Plan`` is torch-free. It says:
- which parts get built and where each one comes from (``parts``: identity, bicubic, init, stage; the
  discriminator and the frozen feature extractor only when a weighted loss term needs them);
- the loss terms as configured objects that declare what they need (``terms``; ``LOSS_TERMS`` is the one
  table of term names);
- which config parts hold pretrained files (``config_parts``; ``ulrzoo.config.validation.check_weights`` looks them up);
- the stages it takes parts from, with their overrides and cache keys (``stage_plans``);
- which overrides make up a run's identity (``ulrzoo.config.identity``, re-exported here).

``validate`` (ulrzoo.config.validation), the weights check and CLI, the stages, ``run.build_module``, eval, predict,
the zoo registry and the bench read the plan instead of deciding again.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.compose import CONF_DIR, compose
from ulrzoo.config.identity import (  # noqa: F401  (re-exported: the plan holds the identity rules too)
    MODEL_ROOTS,
    STAGE_INHERITED_ROOTS,
    in_folder_name,
    in_identity,
    is_non_identity,
    override_key,
    override_root,
)
from ulrzoo.core.errors import ConfigError


def _recipe_file(name: str):
    """The ``pipeline`` node of conf/pipeline/<name>.yaml, over those of the recipes its defaults list names
    (ours_distilled is ours plus its own keys), as Hydra merges them."""
    raw = OmegaConf.load(CONF_DIR / "pipeline" / f"{name}.yaml")
    assert isinstance(raw, DictConfig), name
    defaults = raw.get("defaults", [])
    bases = [d for d in defaults if isinstance(d, str) and (CONF_DIR / "pipeline" / f"{d}.yaml").is_file()]
    return OmegaConf.merge(*(_recipe_file(b) for b in bases), raw.pipeline)


# Every recipe in conf/pipeline/ (a new pipeline type is one file there).
_RECIPE_FILES = {f.stem: _recipe_file(f.stem) for f in sorted((CONF_DIR / "pipeline").glob("*.yaml"))}


def _recipes() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(pipelines, stages): the recipes split by their ``is_stage`` flag. Pipelines are ordered as the paper's
    table grows, by how many parts they train, then by name (pp, sr_pp, mmt_seg, mmt_sr, fjl, ours, ...)."""
    stages = tuple(name for name, r in _RECIPE_FILES.items() if r.is_stage)
    pipelines = sorted((name for name, r in _RECIPE_FILES.items() if not r.is_stage),
                       key=lambda n: (len(_RECIPE_FILES[n].train), n))
    return tuple(pipelines), stages


PIPELINES, STAGES = _recipes()


@dataclass(frozen=True)
class LossTerm:
    """A term of L = (1-alpha) * sum_sr w_k * term_k + alpha * (CE + sum_seg w_k * term_k); ``needs`` is the
    part it cannot go without, ``side`` whether it belongs to the SR side or, like CE, the segmentation side."""

    name: str
    needs: str | None
    what: str
    side: str = "sr"


# The one table of the SR-side loss terms a pipeline may weight (`pipeline.weights`); CE is weighted by alpha.
LOSS_TERMS: Mapping[str, LossTerm] = MappingProxyType({t.name: t for t in (
    LossTerm("l1", None, "pixel L1 (ESRGAN)"),
    LossTerm("l2", None, "pixel mean squared error (the paper's L_2)"),
    LossTerm("fea", "afe", "L1 + (1 - cos) of L2-normalised extractor features (the paper's L_fea)"),
    LossTerm("percep", "afe", "L1 of raw VGG features (ESRGAN's perceptual loss)"),
    LossTerm("adv", "disc", "non-saturating BCE through the discriminator (the paper's L_adv)"),
    LossTerm("boundary", "seg", "CE over the band around ground-truth boundaries, BF's tolerance wide (not in "
                                "the paper: its discussion's fix for the weak BF)", side="seg"),
    LossTerm("kd", "teacher", "KL divergence to a trained teacher's HR logits at pipeline.kd_temperature, "
                              "times its square (Hinton et al. 2015; not in the paper)", side="seg"),
)})
CE = LossTerm("ce", "seg", "pixel-wise cross-entropy, weighted by alpha (the paper's L_ce)")

# Where a part may come from, and the stage that provides it.
PART_SOURCES = {"sr": ("identity", "bicubic", "init", "stage"), "seg": ("none", "init", "stage")}
STAGE_FOR_PART = {"sr": "sr_pretrain", "seg": "hr_seg"}
# What the image metrics (PSNR, SSIM, LPIPS, FID, MPICD) score against the HR image, by SR source.
SCORED_IMAGE = {"identity": None, "bicubic": "the bicubic upsampling of the LR input (no SR network)",
                "init": "the SR network's output", "stage": "the SR network's output"}


@dataclass(frozen=True)
class Recipe:
    """What a pipeline trains and with which losses: L = (1-alpha) * sum_k w_k * term_k + alpha * CE.

    ``weights`` holds only the nonzero SR-side weights: a term with weight 0 is never computed."""

    name: str
    input: str = "lr"                   # "lr" (the ULR image) or "hr" (the HR-trained segmenter stage)
    train: tuple[str, ...] = ()         # subset of ("sr", "seg")
    alpha: float = 1.0
    weights: dict[str, float] = field(default_factory=dict)
    monitor: str = "val/mIoU"

    @classmethod
    def from_config(cls, p) -> Recipe:
        weights = {str(k): float(v) for k, v in dict(p.weights).items()}
        unknown = sorted(set(weights) - set(LOSS_TERMS))
        if unknown:
            raise ConfigError(f"pipeline.weights has unknown terms {unknown}; known: {', '.join(LOSS_TERMS)}")
        return cls(name=str(p.name), input=str(p.input), train=tuple(p.train), alpha=float(p.alpha),
                   weights={k: v for k, v in weights.items() if v != 0.0}, monitor=str(p.monitor))

    @property
    def sr_weights(self) -> dict[str, float]:
        """The SR-side terms that actually contribute (none when alpha == 1)."""
        return {k: w for k, w in self.weights.items() if LOSS_TERMS[k].side == "sr"} if self.alpha < 1.0 else {}

    @property
    def seg_weights(self) -> dict[str, float]:
        """The segmentation-side terms beside CE that actually contribute (none when alpha == 0)."""
        return {k: w for k, w in self.weights.items() if LOSS_TERMS[k].side == "seg"} if self.alpha > 0 else {}

    @property
    def terms(self) -> tuple[LossTerm, ...]:
        """Every term this recipe computes: CE when alpha > 0, then the weighted SR- and seg-side terms."""
        return ((CE,) if self.alpha > 0 else ()) + tuple(LOSS_TERMS[k] for k in (*self.sr_weights, *self.seg_weights))

    def needs(self, part: str) -> bool:
        return any(t.needs == part for t in self.terms)

    def for_inference(self) -> Recipe:
        """The same pipeline with nothing to train (eval, predict, the bench's inference)."""
        return Recipe(self.name, self.input, (), self.alpha, {}, self.monitor)


@dataclass(frozen=True)
class PartPlan:
    """One part of the run: where it comes from and whether it trains."""

    source: str              # identity | bicubic | init | stage (sr); init | stage (seg); built (disc, afe)
    trains: bool = False
    stage: str | None = None  # the stage it is loaded from


@dataclass(frozen=True)
class StagePlan:
    """A prerequisite stage: its name, the overrides it is composed with, its cache key."""

    name: str
    part: str
    overrides: tuple[str, ...]
    key: str


STAGE_FORMAT = 2  # bump when stage artifacts change meaning: every key changes with it (2: PIL-exact degradation)


# stage -> the roots it does not take from the run that needs it (``pipeline.not_inherited``: the teacher of a
# distilled run is the paper-shaped Ours whatever generator the student has).
NOT_INHERITED = {name: frozenset(r.get("not_inherited", [])) for name, r in _RECIPE_FILES.items()}


def stage_overrides(run_overrides, stage: str, own_roots=frozenset()) -> list[str]:
    """The overrides a stage is composed with: the run's inherited ones, the stage, one device.

    ``own_roots`` (a stage run by name: the roots of its key parts, ``identity.key_roots``): the stage's own
    recipe settings are kept too (`pipeline.weights.adv=0`), all but the `+pipeline=` choice itself. A stage's
    ``pipeline.not_inherited`` roots are never taken from the run that needs it."""
    inherited = STAGE_INHERITED_ROOTS - NOT_INHERITED.get(stage, frozenset())
    kept = [str(o) for o in run_overrides if override_root(o) in inherited
            or (override_root(o) in own_roots and override_key(o) != "pipeline")]
    # A stage trains on one device: a DDP launch inside a run's stage resolution would re-enter it.
    return kept + [f"+pipeline={stage}", "trainer.devices=1"]


def stage_key(cfg: DictConfig) -> str:
    """sha256 over the resolved config parts that determine a stage's result (pipeline.key_parts)."""
    picked = {}
    for part in cfg.pipeline.key_parts:
        node = OmegaConf.select(cfg, part)
        picked[part] = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
    for part in cfg.pipeline.get("key_ignore", []):
        root, _, leaf = part.rpartition(".")
        holder = picked.get(root) if root else picked
        if isinstance(holder, dict):
            holder.pop(leaf, None)
    picked["format"] = STAGE_FORMAT
    blob = json.dumps(picked, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class Plan:
    """What one run builds, trains, needs and is; see the module docstring."""

    pipeline: str
    seg_name: str
    is_stage: bool
    recipe: Recipe
    parts: Mapping[str, PartPlan]
    use_depth: bool
    sr_in: int | None
    overrides: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg: DictConfig, overrides=()) -> Plan:
        """The plan of ``cfg`` (raises ConfigError naming the keys of a recipe that cannot run)."""
        p = cfg.pipeline
        for key in ("sr", "seg"):
            if p[f"{key}_from"] not in PART_SOURCES[key]:
                raise ConfigError(f"pipeline.{key}_from={p[key + '_from']!r} is not one of {PART_SOURCES[key]}")
        if p.input not in ("hr", "lr"):
            raise ConfigError(f"pipeline.input={p.input!r} is not one of ('hr', 'lr')")
        recipe = Recipe.from_config(p)
        for part in recipe.train:
            if part not in PART_SOURCES:
                raise ConfigError(f"pipeline.train lists {part!r}; trainable parts are 'sr' and 'seg'")
            if p[part + "_from"] in ("none", "identity", "bicubic"):
                raise ConfigError(f"pipeline.train includes {part!r} but pipeline.{part}_from="
                                  f"{p[part + '_from']!r} has nothing to train")
        if not 0.0 <= recipe.alpha <= 1.0:
            raise ConfigError(f"pipeline.alpha={recipe.alpha} must lie in [0, 1]")
        if recipe.alpha > 0 and p.seg_from == "none":
            raise ConfigError(f"pipeline.alpha={recipe.alpha} weights a CE loss but pipeline.seg_from='none' "
                              "has no segmenter")
        for term in recipe.terms:
            if term.needs in ("afe", "disc") and cfg.get(term.needs) is None:
                options = "vgg|agglomerative|timm|radio" if term.needs == "afe" else "rgb|sad"
                raise ConfigError(f"pipeline.weights.{term.name} > 0 needs a "
                                  f"{'feature extractor' if term.needs == 'afe' else 'discriminator'}, but "
                                  f"{term.needs}=null; set {term.needs}={options}")
        if recipe.needs("disc") and int(cfg.disc.num_classes) not in (0, int(cfg.num_classes)):
            raise ConfigError(f"disc.num_classes={cfg.disc.num_classes} must be 0 (RGB) or "
                              f"num_classes={cfg.num_classes} (SAD)")
        if recipe.needs("disc") and int(cfg.disc.num_classes) > 0 and p.seg_from == "none":
            raise ConfigError("disc=sad conditions on the segmentation, but pipeline.seg_from='none'")
        if recipe.train and not recipe.terms:
            raise ConfigError(f"pipeline {p.name} trains {list(recipe.train)} but every loss weight is 0")
        if "sr" in recipe.train and not recipe.sr_weights and p.seg_from == "none":
            raise ConfigError("pipeline.train has 'sr' but no loss reaches it")

        parts = {"sr": PartPlan(str(p.sr_from), "sr" in recipe.train,
                                STAGE_FOR_PART["sr"] if p.sr_from == "stage" else None)}
        if p.seg_from != "none":
            parts["seg"] = PartPlan(str(p.seg_from), "seg" in recipe.train,
                                    STAGE_FOR_PART["seg"] if p.seg_from == "stage" else None)
        for extra in ("disc", "afe"):
            if recipe.needs(extra):
                parts[extra] = PartPlan("built", trains=extra == "disc")
        if recipe.needs("teacher"):   # pipeline=ours_distilled: a trained model's logits, from its stage, frozen
            teacher = str(p.get("teacher_from", ""))
            if teacher not in STAGES:
                raise ConfigError(f"pipeline.weights.kd > 0 needs a teacher stage: pipeline.teacher_from="
                                  f"{teacher or None} is not one of the stages {STAGES}")
            parts["teacher"] = PartPlan("stage", trains=False, stage=teacher)
        afe_stage = OmegaConf.select(cfg, "afe.from_stage", default=None) if "afe" in parts else None
        if afe_stage is not None:   # afe=hr_seg: the segmenter of that stage, frozen
            if afe_stage != STAGE_FOR_PART["seg"]:
                raise ConfigError(f"afe.from_stage={afe_stage}: the feature extractor can come from the "
                                  f"{STAGE_FOR_PART['seg']} stage only")
            parts["afe"] = PartPlan("stage", trains=False, stage=afe_stage)
        sr_in = int(cfg.sr.in_size) if p.sr_from in ("init", "stage") else None
        return cls(pipeline=str(p.name), seg_name=str(OmegaConf.select(cfg, "seg.name", default="none")),
                   is_stage=bool(p.is_stage), recipe=recipe, parts=MappingProxyType(parts),
                   use_depth=bool(cfg.data.get("depth", False)) and "seg" in parts, sr_in=sr_in,
                   overrides=tuple(map(str, overrides or ())))

    # ---- parts ------------------------------------------------------------------------------------
    def builds(self, part: str) -> bool:
        return part in self.parts

    @property
    def train(self) -> tuple[str, ...]:
        return self.recipe.train

    @property
    def trains(self) -> bool:
        return bool(self.recipe.train)

    @property
    def scored_image(self) -> str | None:
        return SCORED_IMAGE[self.parts["sr"].source]

    @property
    def config_parts(self) -> tuple[str, ...]:
        """The config nodes whose pretrained files this run reads: the segmenter, the feature extractor,
        and the image metrics' backbones when there is an SR step to score."""
        out = [name for name in ("seg", "afe") if name in self.parts]
        if self.parts["sr"].source != "identity":
            out.append("metrics")
        return tuple(out)

    # ---- stages -----------------------------------------------------------------------------------
    @property
    def stage_parts(self) -> dict[str, str]:
        """part -> the stage it is loaded from."""
        return {name: part.stage for name, part in self.parts.items() if part.stage}

    def stage_plans(self) -> dict[str, StagePlan]:
        """part -> StagePlan (composes each stage's config to compute its key)."""
        out = {}
        for part, stage in self.stage_parts.items():
            overrides = stage_overrides(self.overrides, stage)
            out[part] = StagePlan(stage, part, tuple(overrides), stage_key(compose(overrides)))
        return out
