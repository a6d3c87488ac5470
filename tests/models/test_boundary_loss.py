"""The boundary-aware term (pipeline.weights.boundary): its band, its value by hand, its place in the recipe."""

from __future__ import annotations

import math

import pytest
import torch

from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import compose, validate
from ulrzoo.train.losses import boundary_band, boundary_cross_entropy, combine
from ulrzoo.train.run import build_module
from ulrzoo.zoo.registry import get_entry

from helpers.stages import FRESH_AFE


def halves(height: int = 6, width: int = 6) -> torch.Tensor:
    """Class 0 on the left half, class 1 on the right: one vertical boundary between columns 2 and 3."""
    target = torch.zeros(1, height, width, dtype=torch.long)
    target[..., width // 2:] = 1
    return target


def test_band_is_the_pixels_within_the_radius_of_another_class():
    band = boundary_band(halves(), radius=1)
    expected = torch.zeros(1, 6, 6, dtype=torch.bool)
    expected[..., 2:4] = True                            # a 3x3 window there holds both classes
    assert torch.equal(band, expected)
    assert torch.equal(boundary_band(halves(), radius=2)[0, 0], torch.tensor([0, 1, 1, 1, 1, 0], dtype=torch.bool))


def test_ignored_pixels_neither_belong_to_the_band_nor_make_one():
    target = torch.zeros(1, 5, 5, dtype=torch.long)
    target[0, 2, 2] = 255                                # an unlabelled pixel inside one class: no boundary
    assert not boundary_band(target, radius=1).any()


def test_value_on_a_hand_made_map_equals_the_hand_computation():
    target = halves()                                    # 6x6: diagonal 8.49, 0.0075 * 8.49 -> radius 1
    margin = 2.0
    logits = torch.zeros(1, 2, 6, 6)
    logits[:, 0] = margin                                # every pixel predicts class 0 with margin 2
    # the band: column 2 (class 0, CE = log(1 + e^-2)) and column 3 (class 1, CE = log(1 + e^2)), 6 pixels each
    expected = (math.log1p(math.exp(-margin)) + math.log1p(math.exp(margin))) / 2
    assert boundary_cross_entropy(logits, target).item() == pytest.approx(expected, rel=1e-6)
    plain = torch.zeros(1, 2, 4, 4, requires_grad=True)
    no_edge = boundary_cross_entropy(plain, torch.zeros(1, 4, 4, dtype=torch.long))
    assert no_edge.item() == 0.0 and no_edge.requires_grad


def test_the_term_joins_ce_on_the_segmentation_side_of_the_recipe(tmp_path):
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "pipeline.weights.boundary=1.0", f"paths.output_dir={tmp_path}"])
    validate(cfg)
    recipe = Plan.from_config(cfg).recipe
    assert recipe.seg_weights == {"boundary": 1.0} and "boundary" not in recipe.sr_weights
    assert [t.name for t in recipe.terms] == ["ce", "l2", "fea", "adv", "boundary"]
    terms = {"ce": torch.tensor(2.0), "l2": torch.tensor(3.0), "fea": torch.tensor(0.0), "adv": torch.tensor(0.0),
             "boundary": torch.tensor(5.0)}
    total = combine(terms, recipe.sr_weights, recipe.alpha, recipe.seg_weights)
    assert total.item() == pytest.approx((1 - 0.3) * 0.5 * 3.0 + 0.3 * (2.0 + 1.0 * 5.0))


@pytest.mark.parametrize("entry, seg", [("ours-boundary", "deeplab"), ("ours-boundary-df", "dformer")])
def test_zoo_entries_weight_the_boundary_term(entry, seg):
    found = get_entry(entry)
    cfg = compose([*found.overrides, f"zoo={entry}"])
    assert cfg.seg.name == seg and cfg.pipeline.weights.boundary > 0 and found.tables == ("ours",)


def test_a_training_step_computes_and_adds_the_term(tiny_cfg, tmp_path):
    cfg, _ = tiny_cfg("ours", "deeplab", tmp_path, "pipeline.weights.boundary=2.0", "pipeline.sr_from=init",
                      "pipeline.seg_from=init", FRESH_AFE)
    module = build_module(cfg, stages={}).eval()
    g = torch.Generator().manual_seed(0)
    label = halves(32, 32).repeat(2, 1, 1)
    batch = {"hr": torch.rand(2, 3, 32, 32, generator=g), "lr": torch.rand(2, 3, 16, 16, generator=g), "label": label}
    with torch.no_grad():
        _, logits, terms = module.generator_terms(batch)
    assert terms["boundary"].item() == pytest.approx(boundary_cross_entropy(logits, label).item())
    without = {k: v for k, v in terms.items() if k != "boundary"}
    with_term = combine(terms, module.recipe.sr_weights, module.recipe.alpha, module.recipe.seg_weights)
    assert (with_term - combine(without, module.recipe.sr_weights, module.recipe.alpha)).item() == pytest.approx(
        0.3 * 2.0 * terms["boundary"].item(), rel=1e-5)
