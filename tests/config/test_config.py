"""The config tree: every pipeline x backbone composes, scale=paper sets the paper's values, bad input fails early."""

from __future__ import annotations

import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from ulrzoo.config.compose import _for_seg, choices
from ulrzoo.config.plan import PIPELINES, stage_key, stage_overrides
from ulrzoo.config.validation import ConfigError, compose, validate
from ulrzoo.inference.parts import instantiate_part as build

SEGS = tuple(choices("seg"))  # every backbone in conf/seg/


@pytest.mark.parametrize("seg", SEGS)
@pytest.mark.parametrize("pipeline", PIPELINES + ("hr_seg", "sr_pretrain"))
def test_every_pair_composes_and_validates(pipeline, seg):
    cfg = compose([f"+pipeline={pipeline}", f"+seg={seg}"])
    validate(cfg)
    assert cfg.pipeline.name == pipeline and cfg.seg.name == seg
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves


def test_depth_needs_an_rgbd_backbone():
    with pytest.raises(ConfigError, match=r"data\.depth=true .* seg=deeplab is RGB-only"):
        validate(compose(["+pipeline=ours", "+seg=deeplab", "data.depth=true"]))
    with pytest.raises(ConfigError, match=r"seg\.depth_source=depth needs .* data\.depth=true"):
        validate(compose(["+pipeline=ours", "+seg=dformer", "seg.depth_source=depth"]))
    rgbd = compose(["+pipeline=ours", "+seg=dformer", "data.depth=true"])
    validate(rgbd)
    assert rgbd.seg.depth_source == "depth"
    assert compose(["+pipeline=ours", "+seg=dformer"]).seg.depth_source == "rgb"  # the official RGB-only input


def test_dformer_variant_by_scale():
    assert compose(["+pipeline=fjl", "+seg=dformer", "scale=paper"]).seg.variant == "large"
    quick = compose(["+pipeline=fjl", "+seg=dformer"]).seg
    assert quick.variant == "tiny" and list(quick.depths) == [1, 1, 2, 1]


def test_ablations_are_config_deltas():
    ours = compose(["+pipeline=ours", "+seg=deeplab"])
    # the quick scale's AFE: the hr_seg stage's segmenter (afe=hr_seg), offline and task-aware
    assert ours.disc.num_classes == 14 and ours.afe._target_.endswith("SegmenterFeatures")
    assert ours.afe.from_stage == "hr_seg"
    no_sad = compose(["+pipeline=ours", "+seg=deeplab", "disc=rgb"])
    assert no_sad.disc.num_classes == 0
    no_afe = compose(["+pipeline=ours", "+seg=deeplab", "afe=vgg"])
    assert no_afe.afe._target_.endswith("VGGFeatures")
    fjl = compose(["+pipeline=fjl", "+seg=deeplab"])
    assert (fjl.disc.num_classes, fjl.afe._target_) == (0, no_afe.afe._target_)


def test_paper_scale_sets_every_value_of_the_paper():
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "scale=paper"])
    c = OmegaConf.to_container(cfg, resolve=True)
    assert (c["scale"]["hr"], c["degrade"]["lr_size"], c["scale"]["sr_in"]) == (384, 16, 96)
    assert (c["sr"]["num_block"], c["sr"]["num_feat"], c["sr"]["growth"], c["sr"]["scale"]) == (23, 64, 32, 4)
    assert (c["seg"]["encoder_depth"], c["seg"]["output_stride"]) == (101, 16)
    weights = c["pipeline"]["weights"]   # the paper's three terms; ulrzoo's boundary term is declared, and off
    assert {k: w for k, w in weights.items() if w} == {"l2": 0.5, "fea": 0.01, "adv": 0.01} and weights["boundary"] == 0
    assert c["pipeline"]["alpha"] == 0.3
    assert c["optim"] == {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-4, "betas": [0.9, 0.999],
                          "weight_decay": 0.0}
    assert c["scale"]["batch_size"] == 16 and c["trainer"]["max_epochs"] == 100
    assert c["pipeline"]["monitor"] == "val/mIoU" and c["num_classes"] == 14 and c["count_background"] is True
    assert c["degrade"]["method"] == "bicubic" and c["afe"]["_target_"].endswith("RadioFeatures")
    sam = OmegaConf.to_container(compose(["+pipeline=fjl", "+seg=sam", "scale=paper"]).seg, resolve=True)
    assert (sam["variant"], sam["img_size"], sam["embed_dim"]) == ("vit_b", 384, None)


def test_quick_and_paper_differ_in_sizes_lengths_and_the_documented_recipe_only():
    """Besides sizes and lengths, the quick recipe departs from the paper in the keys docs/FIDELITY.md lists."""
    quick = OmegaConf.to_container(compose(["+pipeline=ours", "+seg=sam"]), resolve=True)
    paper = OmegaConf.to_container(compose(["+pipeline=ours", "+seg=sam", "scale=paper"]), resolve=True)
    recipe = {"optim.lr": (1e-3, 1e-4), "sr.bicubic_skip": (True, False), "seg.patch_size": (8, 16)}
    for dotted, (at_quick, at_paper) in recipe.items():
        root, leaf = dotted.split(".")
        assert (quick[root].pop(leaf), paper[root].pop(leaf)) == (at_quick, at_paper), dotted
    for key in ("pipeline", "optim", "degrade", "num_classes", "count_background", "disc"):
        if key == "pipeline":
            quick[key].pop("max_epochs"), paper[key].pop("max_epochs")
        assert quick[key] == paper[key], key
    assert quick["sr"]["_target_"] == paper["sr"]["_target_"] and quick["seg"]["_target_"] == paper["seg"]["_target_"]


def test_the_nav_recipe_is_quick_with_longer_joint_training_and_shares_the_cnn_stages():
    """scale=nav (Table 9's recipe): quick's every value but its name and the joint epochs, so the stages (keyed
    on their resolved config) are quick's own, reused from the cache."""
    quick, nav = (OmegaConf.to_container(compose(["+pipeline=ours", "+seg=deeplab", *o]), resolve=True)
                  for o in ([], ["scale=nav"]))
    assert (quick["scale"].pop("name"), nav["scale"].pop("name")) == ("quick", "nav")
    qe, ne = quick["scale"].pop("epochs"), nav["scale"].pop("epochs")
    assert (qe.pop("joint"), ne.pop("joint")) == (2, 10) and qe == ne
    assert quick["scale"] == nav["scale"] and quick["seg"] == nav["seg"] and quick["sr"] == nav["sr"]
    stage = stage_overrides([], "hr_seg")
    keys = [stage_key(compose(["+seg=deeplab", "data=simworld", *stage, *o])) for o in ([], ["scale=nav"])]
    assert keys[0] == keys[1]


def test_hr_seg_epochs_may_differ_per_backbone():
    """Quick: the adapter ViT's HR stage trains 80 epochs, the CNNs' 40 (docs/FIDELITY.md); an integer override sets
    every backbone, an entry one backbone; the paper trains 100 for all."""
    def epochs(*overrides):
        return compose(["+pipeline=hr_seg", *overrides]).pipeline.max_epochs
    assert {seg: epochs(f"+seg={seg}") for seg in SEGS} == {"deeplab": 40, "dformer": 40, "sam": 80}
    assert {epochs(f"+seg={seg}", "scale.epochs.hr_seg=3") for seg in SEGS} == {3}
    one = "+scale.epochs.hr_seg.deeplab=7"
    assert (epochs("+seg=deeplab", one), epochs("+seg=dformer", one)) == (7, 40)
    assert {epochs(f"+seg={seg}", "scale=paper") for seg in SEGS} == {100}
    # the stage a run needs is composed from the run's overrides, so it gets its backbone's count
    assert compose(stage_overrides(["+pipeline=fjl", "+seg=sam"], "hr_seg")).pipeline.max_epochs == 80


def test_a_per_backbone_value_without_default_names_the_backbone():
    with pytest.raises(ConfigError, match=r"no entry for seg=sam and no `default`"):
        _for_seg(OmegaConf.create({"deeplab": 4}), "sam")
    assert (_for_seg(OmegaConf.create({"default": 4, "sam": 9}), "sam"),
            _for_seg(OmegaConf.create({"default": 4, "sam": 9}), "dformer"), _for_seg(5, "sam")) == (9, 4, 5)


@pytest.mark.parametrize("overrides, keys", [
    (["+pipeline=ours", "+seg=sam", "~disc"], "pipeline.weights.adv"),
    (["+pipeline=fjl", "+seg=sam", "~afe"], "afe=null"),
    (["+pipeline=fjl", "+seg=sam", "pipeline.alpha=1.5"], "pipeline.alpha"),
    (["+pipeline=fjl", "+seg=sam", "degrade.lr_size=64"], "degrade.lr_size"),
    (["+pipeline=fjl", "+seg=sam", "scale.sr_in=24"], "scale.hr"),
    (["+pipeline=pp", "+seg=sam", "pipeline.train=[sr]"], "pipeline.train"),
    (["+pipeline=fjl", "+seg=sam", "+pipeline.weights.foo=1"], "pipeline.weights"),
])
def test_incompatible_combinations_name_the_keys(overrides, keys):
    with pytest.raises(ConfigError, match=keys.replace(".", r"\.").replace("[", r"\[")):
        validate(compose(overrides))


def test_parts_build_from_config():
    cfg = compose(["+pipeline=ours", "+seg=deeplab"])
    disc = build(cfg.disc)
    assert disc.num_classes == 14
    assert build(None) is None


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ulrzoo", *args], capture_output=True, text=True, timeout=120)


def test_cli_without_choices_lists_them():
    out = _cli()
    assert out.returncode == 2
    for name in PIPELINES + SEGS:
        assert name in out.stderr


def test_cli_unknown_pipeline_lists_valid_ones():
    out = _cli("+pipeline=nope", "+seg=sam")
    assert out.returncode != 0
    assert "pipeline/nope" in out.stderr and all(p in out.stderr for p in PIPELINES)


def test_cli_incompatible_config_exits_with_a_config_error():
    out = _cli("+pipeline=ours", "+seg=sam", "~disc")
    assert out.returncode == 2 and "disc=null" in out.stderr


@pytest.mark.parametrize(("scale", "expected"), [("paper", 101), ("medium", 18), ("quick", 18)])
def test_a_backbone_may_keep_per_scale_sizes_in_its_own_file(scale, expected):
    """`${ulrzoo_by_scale:{...}}` in a conf/seg file: the entry for the run's scale, else `default`; a table with
    neither is refused naming the scale."""
    cfg = compose(["+pipeline=fjl", "+seg=deeplab", f"scale={scale}"])
    OmegaConf.set_struct(cfg, False)
    cfg.seg.width = "${ulrzoo_by_scale:{paper: 101, default: 18}}"
    cfg.seg.bad = "${ulrzoo_by_scale:{tiny: 1}}"
    assert cfg.seg.width == expected
    with pytest.raises(Exception, match=f"no entry for scale={scale}"):
        _ = cfg.seg.bad
