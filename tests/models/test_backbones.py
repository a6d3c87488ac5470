"""One generic suite for the segmentation backbones (deeplab, sam, dformer), in the spirit of
segmentation_models_pytorch's model tests: shapes, gradients, train/eval behaviour, state-dict
round trips, the pipelines' freezing rules, bad input, and parameter counts at the paper scale
checked against independent computations (torchvision / segment_anything builders, layer shapes).
"""

from __future__ import annotations

import re

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from ulrzoo.config.compose import choices
from ulrzoo.config.validation import compose
from ulrzoo.inference.parts import instantiate_part as build
from ulrzoo.models.segmenter import Segmenter
from ulrzoo.train.run import build_module

from helpers.stages import no_stage

NUM_CLASSES = 14
# Every backbone in conf/seg/, plus the variants a seg config's own switch makes: name -> overrides.
VARIANTS = {**{seg: [f"+seg={seg}"] for seg in choices("seg")},
            "sam_decoder": ["+seg=sam", "seg.head=sam_decoder"]}
SEGS = tuple(VARIANTS)
PIPELINES_ALL = ("pp", "sr_pp", "mmt_sr", "mmt_seg", "fjl", "ours", "hr_seg")
FROZEN_SEG_PIPELINES = {"pp", "sr_pp", "mmt_sr"}  # their `train` list has no "seg"
# Parameters a backbone creates but never uses in its forward (so they get no gradient):
# (DFormer no longer creates the unused norm0..norm3 by default: stage_norms=False, the current official code.)
UNUSED_PARAMS = {"deeplab": set(), "sam": set(), "sam_decoder": set(), "dformer": set()}


def build_seg(seg: str, scale: str = "quick", seed: int = 0) -> nn.Module:
    """The backbone as the pipelines build it: quick scale (64 px) or paper scale (384 px)."""
    torch.manual_seed(seed)
    cfg = compose(["+pipeline=fjl", *VARIANTS[seg], f"scale={scale}"])
    assert int(cfg.scale.hr) == (64 if scale == "quick" else 384)
    return build(cfg.seg)


def is_sam_trainable_name(name: str) -> bool:
    """SAM's trainable part by name: the adapters and the semantic head."""
    return "adapter" in name or name.startswith("head.")


def batchnorms(model: nn.Module) -> dict[str, nn.modules.batchnorm._BatchNorm]:
    return {n: m for n, m in model.named_modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)}


def state_copy(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Run this file single-threaded: on the shared 2-core machine, two intra-op threads competing with
    other processes made these small convolutions ~50x slower (OpenMP threads waiting on each other)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def quick_models() -> dict[str, nn.Module]:
    """One quick build per backbone, shared by the forward/backward cases (grads are reset per case)."""
    return {seg: build_seg(seg) for seg in SEGS}


# ---------------------------------------------------------------- forward / backward
@pytest.mark.parametrize("seg", SEGS)
@pytest.mark.parametrize("shape", [(1, 64, 64), (1, 50, 70), (2, 50, 70), (2, 96, 80)], ids=lambda s: "x".join(map(str, s)))
def test_forward_backward_shapes_and_gradients(quick_models, seg, shape):
    model = quick_models[seg].train()
    for p in model.parameters():
        p.grad = None
    batch, height, width = shape
    g = torch.Generator().manual_seed(1)
    x = torch.rand(batch, 3, height, width, generator=g)
    labels = torch.randint(0, NUM_CLASSES, (batch, height, width), generator=g)

    logits = model(x)
    assert logits.shape == (batch, NUM_CLASSES, height, width)
    assert torch.isfinite(logits).all()
    F.cross_entropy(logits, labels).backward()

    trainable = {n: p for n, p in model.named_parameters() if p.requires_grad}
    assert trainable, "the backbone has no trainable parameters"
    without_grad = {n for n, p in trainable.items() if p.grad is None}
    assert without_grad == UNUSED_PARAMS[seg]
    for name, p in trainable.items():
        if p.grad is not None:
            assert torch.isfinite(p.grad).all(), name
    frozen = [n for n, p in model.named_parameters() if not p.requires_grad]
    assert all(dict(model.named_parameters())[n].grad is None for n in frozen)
    # the output layer (the last trainable parameters registered) certainly moves
    last_weight = [p for n, p in trainable.items() if n.endswith("weight") and p.grad is not None][-1]
    assert last_weight.grad.abs().sum() > 0
    assert sum(float(p.grad.abs().sum()) for p in trainable.values() if p.grad is not None) > 0


# ---------------------------------------------------------------- train / eval behaviour
@pytest.mark.parametrize("seg", SEGS)
def test_eval_is_deterministic(seg):
    model = build_seg(seg).eval()
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        first, second = model(x), model(x)
    assert torch.equal(first, second)


@pytest.mark.parametrize("seg", SEGS)
def test_batchnorm_statistics_update_in_train_only(seg):
    model = build_seg(seg)
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(3))
    norms = batchnorms(model)
    if seg.startswith("sam"):  # a ViT with LayerNorms: there are no running statistics at all
        assert norms == {}
    else:
        assert norms, f"{seg} should contain BatchNorm layers"

    before = state_copy(model)
    with torch.no_grad():
        model.eval()(x)
    after_eval = model.state_dict()
    assert all(torch.equal(before[k], after_eval[k]) for k in before), "eval forward changed buffers"

    with torch.no_grad():
        model.train()(x)
    after_train = model.state_dict()
    for name in norms:
        assert int(after_train[f"{name}.num_batches_tracked"]) == int(before[f"{name}.num_batches_tracked"]) + 1, name
        assert not torch.equal(after_train[f"{name}.running_var"], before[f"{name}.running_var"]), name
    # nothing but BatchNorm buffers may change in a forward pass
    bn_keys = {f"{n}.{b}" for n in norms for b in ("running_mean", "running_var", "num_batches_tracked")}
    assert all(torch.equal(before[k], after_train[k]) for k in before if k not in bn_keys)


# ---------------------------------------------------------------- save / load
@pytest.mark.parametrize("seg", SEGS)
def test_state_dict_round_trip(seg, tmp_path):
    source, target = build_seg(seg, seed=0).eval(), build_seg(seg, seed=1).eval()
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        expected = source(x)
        assert not torch.equal(expected, target(x)), "two seeds gave the same model: the test would prove nothing"
    path = tmp_path / f"{seg}.pt"
    torch.save(source.state_dict(), path)
    state = torch.load(path, map_location="cpu", weights_only=True)
    assert set(state) == set(target.state_dict())
    target.load_state_dict(state, strict=True)
    with torch.no_grad():
        assert torch.equal(target(x), expected)


# ---------------------------------------------------------------- freezing rules of the pipelines
@pytest.mark.parametrize("seg", SEGS)
@pytest.mark.parametrize("pipeline", PIPELINES_ALL)
def test_trainable_segmenter_parameters_per_pipeline(pipeline, seg, tmp_path, tiny_cfg):
    base, extra = VARIANTS[seg][0].removeprefix("+seg="), VARIANTS[seg][1:]
    cfg, _ = tiny_cfg(pipeline, base, tmp_path, *extra)
    cfg, _ = tiny_cfg(pipeline, base, tmp_path, *extra, *no_stage(cfg))
    module = build_module(cfg, stages={})

    named = dict(module.seg.named_parameters())
    seg_ids = {id(p) for p in named.values()}
    from_pipeline = sum(p.numel() for p in module.trainable_parameters() if id(p) in seg_ids)
    requires_grad = sum(p.numel() for p in named.values() if p.requires_grad)
    if pipeline in FROZEN_SEG_PIPELINES:
        expected = 0
    elif seg.startswith("sam"):
        expected = sum(p.numel() for n, p in named.items() if is_sam_trainable_name(n))
        assert 0 < expected < sum(p.numel() for p in named.values())
    else:
        expected = sum(p.numel() for p in named.values())
    assert from_pipeline == expected
    assert requires_grad == expected


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("seg", SEGS)
@pytest.mark.parametrize("shape", [(1, 2, 64, 64), (3, 64, 64)], ids=["2-channel", "3-D"])
def test_rejects_input_it_cannot_take(seg, shape):
    model = build_seg(seg).eval()
    message = re.escape("(B, 3, H, W)") + ".*" + re.escape(str(shape))
    with pytest.raises(ValueError, match=message):
        model(torch.rand(*shape))


# ---------------------------------------------------------------- the Segmenter contract
@pytest.mark.parametrize("seg", SEGS)
def test_every_backbone_meets_the_segmenter_contract(quick_models, seg):
    """forward(x, depth=None), features(x) and rgb_only, as ulrzoo.models.segmenter says, and rgb_only agrees
    with the backbone's config (validation reads the config, the model reads the attribute)."""
    model = quick_models[seg].eval()
    assert isinstance(model, Segmenter)
    cfg = compose(["+pipeline=fjl", *VARIANTS[seg]])
    assert model.rgb_only is bool(cfg.seg.rgb_only)
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(model(x), model(x, depth=None))
        feats = model.features(x)
    assert feats.ndim == 4 and feats.shape[0] == 2 and feats.shape[2] < 64
    depth = torch.rand(2, 1, 64, 64)
    if model.rgb_only:
        with pytest.raises(ValueError, match="RGB-only"):
            model(x, depth)
    else:
        with torch.no_grad():
            assert model(x, depth).shape == (2, NUM_CLASSES, 64, 64)


def test_a_module_without_the_contract_is_refused_as_a_feature_extractor():
    from ulrzoo.models.afe import SegmenterFeatures

    with pytest.raises(TypeError, match="not a Segmenter"):
        SegmenterFeatures(nn.Conv2d(3, 14, 1))


# ---------------------------------------------------------------- parameter counts at the paper scale
def numel(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def conv(cin: int, cout: int, k: int = 1, bias: bool = False) -> int:
    return cin * cout * k * k + (cout if bias else 0)


def bn(c: int) -> int:
    return 2 * c


def test_deeplab_paper_parameter_count():
    import torchvision

    model = build_seg("deeplab", scale="paper")
    resnet = torchvision.models.resnet101(weights=None)
    encoder = numel(resnet) - numel(resnet.fc)
    # reference.md section 2: ASPP on 2048 channels (1x1 + three 3x3 branches + image pooling, each
    # conv without bias + BN), concat 1280 -> 1x1 256 + BN; decoder 256 -> 48 (1x1 + BN), 304 -> 256 (3x3 + BN),
    # 256 -> 256 (3x3 + BN), 256 -> 14 (1x1 with bias).
    aspp = conv(2048, 256) + 3 * conv(2048, 256, 3) + conv(2048, 256) + 5 * bn(256) + conv(1280, 256) + bn(256)
    decoder = (conv(256, 48) + bn(48) + conv(304, 256, 3) + bn(256) + conv(256, 256, 3) + bn(256)
               + conv(256, NUM_CLASSES, 1, bias=True))
    assert numel(model.backbone) == encoder
    assert numel(model.aspp) == aspp
    assert numel(model.decoder) == decoder
    assert numel(model) == encoder + aspp + decoder
    assert sum(p.numel() for p in model.parameters() if p.requires_grad) == numel(model)


def test_sam_paper_parameter_count():
    from segment_anything import build_sam_vit_b

    model = build_seg("sam", scale="paper")
    named = dict(model.named_parameters())
    reference = numel(build_sam_vit_b(checkpoint=None).image_encoder)  # built for 1024 x 1024 inputs
    # Only the position tables depend on the image size: the absolute embedding (grid x grid x D) and the
    # relative tables (2*grid-1, head_dim) of the 4 global-attention blocks; windowed blocks use 2*14-1 either way.
    dim, head_dim, global_blocks = 768, 768 // 12, 4
    grid_1024, grid_384 = 1024 // 16, 384 // 16
    size_dependent = dim * (grid_1024**2 - grid_384**2) + global_blocks * 2 * head_dim * (
        (2 * grid_1024 - 1) - (2 * grid_384 - 1))
    encoder = sum(p.numel() for n, p in named.items() if n.startswith("encoder.") and "adapter" not in n)
    assert encoder == reference - size_dependent

    adapters_expected = 12 * 2 * (dim * dim // 4 + dim // 4 + dim // 4 * dim + dim)
    adapters = sum(p.numel() for n, p in named.items() if "adapter" in n)
    assert adapters == adapters_expected
    # head: ConvT 256->128 (2x2) + LN2d(128), ConvT 128->64 (2x2) + LN2d(64), 1x1 64->14, all with biases
    head_expected = (conv(256, 128, 2, True) + bn(128) + conv(128, 64, 2, True) + bn(64)
                     + conv(64, NUM_CLASSES, 1, True))
    assert numel(model.head) == head_expected
    assert numel(model) == encoder + adapters_expected + head_expected
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert trainable == adapters_expected + head_expected


def test_sam_decoder_head_paper_parameter_count():
    from segment_anything import build_sam_vit_b

    model = build_seg("sam_decoder", scale="paper")
    official = build_sam_vit_b(checkpoint=None).mask_decoder   # segment_anything's own decoder (4 mask tokens)
    per_token = numel(official.output_hypernetworks_mlps[0]) + official.mask_tokens.weight.shape[1]
    shared = numel(official) - numel(official.iou_prediction_head) - 4 * per_token  # transformer, upscaling, IoU token
    no_mask_embed = 256
    assert numel(model.head) == shared + NUM_CLASSES * per_token + no_mask_embed
    assert all(p.requires_grad for p in model.head.parameters())
    encoder_and_adapters = numel(build_seg("sam", scale="paper")) - numel(build_seg("sam", scale="paper").head)
    assert numel(model) == encoder_and_adapters + numel(model.head)


def test_dformer_paper_parameter_count():
    model = build_seg("dformer", scale="paper")
    assert model.variant == "large"
    # DFormer-L encoder: 37.68 M parameters (the DFormer paper's / official model's count)
    assert abs(numel(model.backbone) / 37.68e6 - 1) < 0.005
    assert numel(model) == numel(model.backbone) + numel(model.decode_head)
