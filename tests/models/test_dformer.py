"""DFormer encoder, Ham/MLP heads and the DFormerSeg wrapper.

Independent references: the key/shape fixtures transcribed from the official source
(tests/fixtures/make_dformer_keys.py, first-release structure with norm0..3), the paper's parameter
counts, numpy NMF updates and BatchNorm / channels-first LayerNorm formulas, and outputs recorded
from the pre-timm implementation (hand-written DropPath / LayerNorm, checked against the official
code in fp64).
"""
from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from timm.layers import DropPath, LayerNorm2d

from ulrzoo.models.dformer import (
    DEPTH_MEAN,
    DEPTH_STD,
    IMAGENET_MEAN,
    IMAGENET_STD,
    DFormerEncoder,
    DFormerSeg,
    build_dformer_encoder,
)
from ulrzoo.models.ham_head import NMF2D, LightHamHead, nmf_multiplicative_step
from ulrzoo.models.pretrained import reset_warn_once

from helpers.paths import TEST_FIXTURES

VARIANTS = ("tiny", "small", "base", "large")
# published encoder sizes (DFormer paper / reference.md section 5), in millions
PAPER_PARAMS_M = {"tiny": 4.96, "small": 17.48, "base": 28.26, "large": 37.68}
QUICK = (1, 1, 1, 1)
NORM_KEYS = [f"norm{i}.{p}" for i in range(4) for p in ("weight", "bias")]


def _fixture(variant: str) -> list[tuple[str, str]]:
    rows = (TEST_FIXTURES / f"dformer_keys_{variant}.tsv").read_text().splitlines()
    return [tuple(row.split("\t")) for row in rows]


def _shape_str(t: torch.Tensor) -> str:
    return "x".join(map(str, t.shape)) if t.ndim else "scalar"


@pytest.fixture(scope="module")
def encoders() -> dict[str, DFormerEncoder]:
    torch.manual_seed(0)
    return {v: build_dformer_encoder(v) for v in VARIANTS}


@pytest.mark.parametrize("variant", VARIANTS)
def test_state_dict_equals_official_fixture(encoders, variant):
    # default = the current official structure: the first release's keys less norm0..3
    mine = [(k, _shape_str(t)) for k, t in encoders[variant].state_dict().items()]
    assert mine == [(k, s) for k, s in _fixture(variant) if k not in NORM_KEYS]
    # stage_norms=True = the first official release, key for key and in order
    legacy = build_dformer_encoder(variant, stage_norms=True)
    assert [(k, _shape_str(t)) for k, t in legacy.state_dict().items()] == _fixture(variant)


@pytest.mark.parametrize("variant", VARIANTS)
def test_parameter_count_matches_paper(encoders, variant):
    count = sum(p.numel() for p in encoders[variant].parameters()) / 1e6
    assert abs(count - PAPER_PARAMS_M[variant]) / PAPER_PARAMS_M[variant] < 0.005
    # the fixture (official structure) gives the same number
    from_fixture = sum(math.prod(int(d) for d in s.split("x")) for k, s in _fixture(variant)
                       if s != "scalar" and ".running_" not in k and k not in NORM_KEYS) / 1e6
    assert from_fixture == pytest.approx(count, rel=1e-9)


def test_official_structure_details(encoders):
    sd = encoders["tiny"].state_dict()
    # stage 1 has window 0 (no global attention): proj takes dim//2*3 inputs, no kv/short_cut_linear
    assert sd["stages.0.0.attn.proj.weight"].shape == (32, 48)
    assert "stages.0.0.attn.kv.weight" not in sd
    # stages 2-4 have window 7: proj takes dim*2, kv and short_cut_linear exist
    assert sd["stages.1.0.attn.proj.weight"].shape == (64, 128)
    assert sd["stages.1.0.attn.short_cut_linear.weight"].shape == (32, 96)
    # depth branch at half width, depth stem from ONE channel
    assert sd["downsample_layers_e.0.0.weight"].shape == (8, 1, 3, 3)
    assert sd["stages.2.0.mlp_e2.fc1.weight"].shape == (64 * 4, 64)
    # the very last block drops the depth update; the one before keeps it
    assert "stages.3.1.mlp_e2.fc1.weight" not in sd and "stages.3.1.attn.proj_e.weight" not in sd
    assert "stages.3.0.mlp_e2.fc1.weight" in sd
    # layer scale init 1e-6; drop path rising linearly to the rate over all blocks
    enc = build_dformer_encoder("tiny", drop_path_rate=0.3)
    assert torch.all(enc.stages[2][0].layer_scale_1 == 1e-6)
    # timm's DropPath in every block (the official builds one for every block, rate 0 included)
    assert all(type(b.dropout_layer) is DropPath for stage in enc.stages for b in stage)
    rates = [b.dropout_layer.drop_prob for stage in enc.stages for b in stage]
    assert rates == pytest.approx(np.linspace(0, 0.3, 13).tolist())


def test_encoder_strides_and_channels():
    torch.manual_seed(0)
    enc = build_dformer_encoder("tiny", depths=QUICK).eval()
    with torch.no_grad():
        feats = enc(torch.randn(2, 3, 50, 70), torch.randn(2, 1, 50, 70))
    # stride-2 convs with padding 1: ceil halving each time (50->25->13->7->4, 70->35->18->9->5)
    assert [tuple(f.shape) for f in feats] == [(2, 32, 13, 18), (2, 64, 7, 9), (2, 128, 4, 5), (2, 256, 2, 3)]


def _write_official_checkpoint(path: Path, ema: dict, plain: dict) -> None:
    torch.save({"epoch": 3, "state_dict": {f"module.backbone.{k}": v for k, v in plain.items()},
                "state_dict_ema": {f"backbone.{k}": v for k, v in ema.items()}}, path)


def test_checkpoint_loading_prefers_ema_and_is_strict(tmp_path):
    torch.manual_seed(0)
    source = build_dformer_encoder("tiny", depths=QUICK)
    ema = {k: torch.randn_like(v) if v.is_floating_point() else v + 5 for k, v in source.state_dict().items()}
    plain = {k: torch.zeros_like(v) for k, v in ema.items()}
    file = tmp_path / "DFormer_Tiny.pth.tar"
    _write_official_checkpoint(file, ema, plain)
    target = build_dformer_encoder("tiny", depths=QUICK)
    target.load_pretrained(file)
    for key, value in target.state_dict().items():
        assert torch.equal(value, ema[key]), key

    # only state_dict, with module. + backbone. prefixes
    torch.save({"state_dict": {f"module.backbone.{k}": v for k, v in ema.items()}}, tmp_path / "plain.pth")
    other = build_dformer_encoder("tiny", depths=QUICK)
    other.load_pretrained(tmp_path / "plain.pth")
    assert torch.equal(other.stages[1][0].attn.kv.weight, ema["stages.1.0.attn.kv.weight"])

    # a tampered key is reported as missing AND unexpected
    tampered = dict(ema)
    tampered["stages.1.0.attn.kv_renamed.weight"] = tampered.pop("stages.1.0.attn.kv.weight")
    _write_official_checkpoint(tmp_path / "bad.pth", tampered, tampered)
    with pytest.raises(RuntimeError) as info:
        build_dformer_encoder("tiny", depths=QUICK).load_pretrained(tmp_path / "bad.pth")
    assert "stages.1.0.attn.kv.weight" in str(info.value) and "kv_renamed" in str(info.value)

    # a wrong variant is a shape mismatch
    with pytest.raises(RuntimeError, match="shape mismatch"):
        build_dformer_encoder("small", depths=QUICK).load_pretrained(file)


def test_missing_checkpoint_messages(tmp_path):
    missing = tmp_path / "DFormer_Tiny.pth.tar"
    with pytest.raises(FileNotFoundError) as info:
        build_dformer_encoder("tiny", depths=QUICK).load_pretrained(missing)
    assert "DFormer_Tiny.pth.tar" in str(info.value) and "paths.weights_dir" in str(info.value)
    with pytest.raises(FileNotFoundError, match="DFormer_Tiny.pth.tar"):
        DFormerSeg(variant="tiny", depths=QUICK, checkpoint=missing, allow_random=False)
    reset_warn_once()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        DFormerSeg(variant="tiny", depths=QUICK, checkpoint=missing, allow_random=True)
        DFormerSeg(variant="tiny", depths=QUICK, checkpoint=missing, allow_random=True)
    assert sum("RANDOM" in str(w.message) for w in caught) == 1


def test_seg_loads_checkpoint_through_constructor(tmp_path):
    torch.manual_seed(1)
    source = build_dformer_encoder("tiny", depths=QUICK)
    file = tmp_path / "DFormer_Tiny.pth.tar"
    torch.save({"state_dict": {f"backbone.{k}": v for k, v in source.state_dict().items()}}, file)
    seg = DFormerSeg(variant="tiny", depths=QUICK, checkpoint=file, allow_random=False)
    assert torch.equal(seg.backbone.stages[3][0].attn.q.weight, source.stages[3][0].attn.q.weight)


@pytest.mark.parametrize("head", ["ham", "mlp"])
@pytest.mark.parametrize("size", [(64, 64), (50, 70)])
@pytest.mark.parametrize("batch", [1, 2])
def test_forward_backward(head, size, batch):
    torch.manual_seed(0)
    # no drop path here: a dropped branch would make the gradient check below flaky
    model = DFormerSeg(num_classes=5, variant="tiny", depths=QUICK, head=head, drop_path_rate=0.0).train()
    x = torch.rand(batch, 3, *size)
    logits = model(x)
    assert logits.shape == (batch, 5, *size)
    target = torch.randint(0, 5, (batch, *size))
    torch.nn.functional.cross_entropy(logits, target).backward()
    for name in ("backbone.stages.0.0.attn.q.weight", "backbone.stages.2.0.mlp_e2.fc1.weight",
                 "backbone.downsample_layers_e.3.1.weight",
                 "decode_head.conv_seg.weight" if head == "ham" else "decode_head.linear_pred.weight"):
        grad = dict(model.named_parameters())[name].grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0, name


def test_depth_sources():
    torch.manual_seed(0)
    model = DFormerSeg(num_classes=4, variant="tiny", depths=QUICK).eval()
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        from_rgb = model(x)
        model.depth_source = "zeros"
        from_zeros = model(x)
        model.depth_source = "depth"
        # official RGB-only behaviour = channel 0 of the normalised RGB feeds the depth stem:
        # a depth map whose depth-normalisation equals the normalised R channel gives the same output
        red_norm = (x[:, :1] - IMAGENET_MEAN[0]) / IMAGENET_STD[0]
        as_depth = model(x, red_norm * DEPTH_STD + DEPTH_MEAN)
        # zeros = a depth map of zeros
        zero_depth = model(x, torch.zeros(2, 1, 64, 64))
        other = model(x, torch.rand(2, 1, 64, 64))
    assert not torch.allclose(from_rgb, from_zeros)
    torch.testing.assert_close(as_depth, from_rgb, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(zero_depth, from_zeros)
    assert not torch.allclose(other, from_zeros)
    with pytest.raises(ValueError, match="depth"):
        model(x)
    with pytest.raises(ValueError, match="depth_source"):
        DFormerSeg(variant="tiny", depths=QUICK, depth_source="lidar")


def test_bad_inputs():
    model = DFormerSeg(num_classes=3, variant="tiny", depths=QUICK)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        model(torch.rand(1, 1, 64, 64))
    with pytest.raises(TypeError, match="float"):
        model(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(ValueError, match="head"):
        DFormerSeg(variant="tiny", depths=QUICK, head="fcn")
    with pytest.raises(ValueError, match="variant"):
        DFormerSeg(variant="huge")
    model.depth_source = "depth"
    with pytest.raises(ValueError, match="matching"):
        model(torch.rand(1, 3, 64, 64), torch.rand(1, 1, 32, 32))


def test_eval_determinism_and_train_randomness():
    torch.manual_seed(0)
    model = DFormerSeg(num_classes=4, variant="tiny", depths=QUICK).eval()
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        torch.manual_seed(123)
        first = model(x)
        torch.manual_seed(456)
        second = model(x)
    assert torch.equal(first, second)
    # in training the NMF bases are random per call (official rand_init): outputs differ
    head = model.decode_head.train()
    feats = [torch.rand(1, c, s, s) for c, s in ((32, 16), (64, 8), (128, 4), (256, 2))]
    with torch.no_grad():
        assert not torch.allclose(head(feats), head(feats))


def _np_lee_seung(x, w, h, steps):
    """Reference multiplicative updates for x ~ w h^T (x: D x N, w: D x R, h: N x R), h then w."""
    errors = [np.linalg.norm(x - w @ h.T)]
    for _ in range(steps):
        h = h * (x.T @ w) / (h @ (w.T @ w) + 1e-6)
        w = w * (x @ h) / (w @ (h.T @ h) + 1e-6)
        errors.append(np.linalg.norm(x - w @ h.T))
    return w, h, errors


def test_nmf_updates_match_numpy_and_decrease_error():
    rng = np.random.default_rng(0)
    x = rng.random((12, 30)) @ np.diag(rng.random(30)) + 0.01  # D=12, N=30, nonnegative
    w0, h0 = rng.random((12, 4)), rng.random((30, 4))
    w_ref, h_ref, errors = _np_lee_seung(x, w0, h0, steps=25)
    assert all(b <= a + 1e-12 for a, b in zip(errors, errors[1:]))  # monotone (Lee & Seung)
    assert errors[-1] < 0.5 * errors[0]

    xt, w, h = (torch.tensor(a)[None] for a in (x, w0, h0))
    torch_errors = [torch.linalg.norm(xt[0] - w[0] @ h[0].T).item()]
    for _ in range(25):
        w, h = nmf_multiplicative_step(xt, w, h)
        torch_errors.append(torch.linalg.norm(xt[0] - w[0] @ h[0].T).item())
    np.testing.assert_allclose(w[0].numpy(), w_ref, rtol=1e-10)
    np.testing.assert_allclose(h[0].numpy(), h_ref, rtol=1e-10)
    np.testing.assert_allclose(torch_errors, errors, rtol=1e-10)


def test_nmf2d_eval_equals_numpy_procedure():
    torch.manual_seed(0)
    nmf = NMF2D(rank=3, eval_steps=7).eval()
    x = torch.rand(2, 8, 4, 5)
    out = nmf(x)
    # reproduce: seeded uniform bases (B*S, D, R), L2-normalised over D; softmax init; 7 steps; final coef
    gen = torch.Generator().manual_seed(0)
    bases_all = torch.rand((2, 8, 3), generator=gen).double().numpy()
    for b in range(2):
        mat = x[b].reshape(8, 20).double().numpy()
        w = bases_all[b] / np.linalg.norm(bases_all[b], axis=0, keepdims=True)
        logits = mat.T @ w
        h = np.exp(logits - logits.max(1, keepdims=True))
        h /= h.sum(1, keepdims=True)
        w, h, _ = _np_lee_seung(mat, w, h, steps=7)
        h = h * (mat.T @ w) / (h @ (w.T @ w) + 1e-6)
        np.testing.assert_allclose(out[b].reshape(8, 20).numpy(), w @ h.T, rtol=1e-4, atol=1e-6)
    assert NMF2D().train_steps == 6 and NMF2D().eval_steps == 7


def test_ham_head_official_layout():
    head = LightHamHead([64, 128, 256], num_classes=14)
    sd = head.state_dict()
    assert sd["squeeze.conv.weight"].shape == (512, 448, 1, 1) and "squeeze.conv.bias" not in sd
    assert sd["hamburger.ham_in.conv.bias"].shape == (512,)  # no norm -> conv bias (mmcv bias='auto')
    assert "hamburger.ham_out.bn.running_var" in sd and "hamburger.ham_out.conv.bias" not in sd
    assert sd["align.conv.weight"].shape == (512, 512, 1, 1)
    assert sd["conv_seg.weight"].shape == (14, 512, 1, 1)
    assert head.dropout.p == pytest.approx(0.1)
    feats = [torch.rand(1, c, s, s) for c, s in ((32, 16), (64, 8), (128, 4), (256, 2))]
    assert head.eval()(feats).shape == (1, 14, 8, 8)  # stride 8
    with pytest.raises(ValueError, match="feature 2"):
        head([feats[0], feats[1], feats[1], feats[3]])


# ------------------------------------------------------------------ decode-head BatchNorm eps (official 1e-3)
def _batchnorms(module: torch.nn.Module) -> dict[str, torch.nn.BatchNorm2d]:
    return {n: m for n, m in module.named_modules() if isinstance(m, torch.nn.BatchNorm2d)}


@pytest.mark.parametrize("head,count", [("ham", 3), ("mlp", 1)])
def test_decode_head_batchnorm_eps_is_official(head, count):
    model = DFormerSeg(num_classes=4, variant="tiny", depths=QUICK, head=head)
    head_bns = _batchnorms(model.decode_head)
    assert len(head_bns) == count and all(m.eps == 1e-3 for m in head_bns.values()), head_bns
    # the official init_weight touches the decode head only: the encoder keeps PyTorch's 1e-5
    assert {m.eps for m in _batchnorms(model.backbone).values()} == {1e-5}
    other = DFormerSeg(num_classes=4, variant="tiny", depths=QUICK, head=head, bn_eps=1e-5)
    assert {m.eps for m in _batchnorms(other.decode_head).values()} == {1e-5}
    with pytest.raises(ValueError, match="bn_eps"):
        DFormerSeg(num_classes=4, variant="tiny", depths=QUICK, head=head, bn_eps=0.0)


def test_config_sets_official_bn_eps_and_no_stage_norms():
    from ulrzoo.config.validation import compose

    seg = compose(["+pipeline=fjl", "+seg=dformer", "scale=quick"]).seg
    assert seg.bn_eps == 1e-3 and isinstance(seg.bn_eps, float)
    assert seg.stage_norms is False


def test_ham_head_batchnorm_output_against_hand_computation():
    """Eval-mode ``squeeze`` (1x1 conv, BN eps 1e-3, ReLU) against numpy, with small running variances."""
    torch.manual_seed(0)
    head = LightHamHead([64, 128, 256], num_classes=3).double().eval()
    block = head.squeeze
    rng = np.random.default_rng(0)
    mean, var = rng.normal(size=512), rng.uniform(1e-4, 1e-2, size=512)
    gamma, beta = rng.normal(1, 0.1, size=512), rng.normal(0, 0.1, size=512)
    with torch.no_grad():
        block.bn.running_mean.copy_(torch.from_numpy(mean))
        block.bn.running_var.copy_(torch.from_numpy(var))
        block.bn.weight.copy_(torch.from_numpy(gamma))
        block.bn.bias.copy_(torch.from_numpy(beta))
        x = torch.from_numpy(rng.normal(size=(2, 448, 3, 4)))
        out = block(x).numpy()
    conv = np.einsum("oc,bchw->bohw", block.conv.weight[:, :, 0, 0].detach().numpy(), x.numpy())
    sl = (None, slice(None), None, None)
    expected = np.maximum((conv - mean[sl]) / np.sqrt(var[sl] + 1e-3) * gamma[sl] + beta[sl], 0)
    np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-12)
    # the old eps (1e-5) would be far off at these variances: the eps matters here
    wrong = np.maximum((conv - mean[sl]) / np.sqrt(var[sl] + 1e-5) * gamma[sl] + beta[sl], 0)
    assert np.abs(wrong - expected).max() > 0.1 * np.abs(expected).max()


# ------------------------------------------------------------------ norm0..norm3: with and without
def _random_state(encoder: DFormerEncoder, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    state = {k: torch.randn(v.shape, generator=g, dtype=v.dtype) if v.is_floating_point() else v.clone()
             for k, v in encoder.state_dict().items()}
    for k, v in state.items():
        if k.endswith("running_var"):
            state[k] = v.abs() + 0.5  # a variance
    return state


def test_state_dicts_with_and_without_stage_norms_load_strictly():
    legacy = build_dformer_encoder("tiny", depths=QUICK, stage_norms=True)
    old_state = _random_state(legacy, 1)  # a first-release state dict: has norm0..3
    assert all(k in old_state for k in NORM_KEYS)
    new_state = {k: v for k, v in old_state.items() if k not in NORM_KEYS}  # current official

    with_norms = build_dformer_encoder("tiny", depths=QUICK)
    assert not any(k in with_norms.state_dict() for k in NORM_KEYS)
    with_norms.load_state_dict(old_state, strict=True)
    assert all(k in old_state for k in NORM_KEYS)  # the caller's dict is left alone
    without = build_dformer_encoder("tiny", depths=QUICK)
    without.load_state_dict(new_state, strict=True)
    for k, v in new_state.items():
        assert torch.equal(with_norms.state_dict()[k], v) and torch.equal(without.state_dict()[k], v), k

    legacy.load_state_dict(old_state, strict=True)
    for k in NORM_KEYS:
        assert torch.equal(legacy.state_dict()[k], old_state[k])
    # the norms are never applied (official forward): all three give the same features
    torch.manual_seed(2)
    rgb, depth = torch.randn(1, 3, 32, 48), torch.randn(1, 1, 32, 48)
    with torch.no_grad():
        outs = [m.eval()(rgb, depth) for m in (with_norms, without, legacy)]
    for feats in outs[1:]:
        for a, b in zip(outs[0], feats):
            assert torch.equal(a, b)

    # stage_norms=True needs them, with a message that names the fix; strict=False takes it as is
    with pytest.raises(RuntimeError, match="stage_norms=False"):
        build_dformer_encoder("tiny", depths=QUICK, stage_norms=True).load_state_dict(new_state, strict=True)
    loose = build_dformer_encoder("tiny", depths=QUICK, stage_norms=True)
    result = loose.load_state_dict(new_state, strict=False)
    assert sorted(result.missing_keys) == sorted(NORM_KEYS) and not result.unexpected_keys
    assert torch.equal(loose.norm2.weight, torch.ones(128))

    # a norm entry of the wrong width (another variant) is still an error
    bad = dict(old_state, **{"norm1.weight": torch.ones(7)})
    with pytest.raises(RuntimeError, match=r"norm1\.weight.*\(7,\).*\(64,\)"):
        build_dformer_encoder("tiny", depths=QUICK).load_state_dict(bad, strict=True)
    # other unknown entries stay unexpected
    with pytest.raises(RuntimeError, match="norm4.weight"):
        build_dformer_encoder("tiny", depths=QUICK).load_state_dict(dict(old_state, **{"norm4.weight": torch.ones(8)}))


def test_nested_and_copied_models_accept_stage_norms():
    torch.manual_seed(0)
    seg = DFormerSeg(num_classes=3, variant="tiny", depths=QUICK)
    state = {k: v.clone() for k, v in seg.state_dict().items()}
    assert not any(k.startswith("backbone.norm") for k in state)
    # an old ulrzoo / first-release full checkpoint (backbone.norm0..3 present) into a fresh model
    old = dict(state, **{f"backbone.norm{i}.{p}": torch.full((d,), 2.0) for i, d in enumerate((32, 64, 128, 256))
                         for p in ("weight", "bias")})
    fresh = copy.deepcopy(DFormerSeg(num_classes=3, variant="tiny", depths=QUICK))
    fresh.load_state_dict(old, strict=True)
    for k, v in state.items():
        assert torch.equal(fresh.state_dict()[k], v), k
    with pytest.raises(RuntimeError, match=r"backbone\.norm3\.bias"):
        bad = dict(old, **{"backbone.norm3.bias": torch.ones(3)})
        DFormerSeg(num_classes=3, variant="tiny", depths=QUICK).load_state_dict(bad)
    # a stage-norm model given a state dict without them: the standard message plus the fix
    with pytest.raises(RuntimeError, match=r"(?s)Missing key.*backbone\.norm0\.weight.*stage_norms=False"):
        DFormerSeg(num_classes=3, variant="tiny", depths=QUICK, stage_norms=True).load_state_dict(state)
    legacy = DFormerSeg(num_classes=3, variant="tiny", depths=QUICK, stage_norms=True)
    legacy.load_state_dict(old, strict=True)
    assert torch.equal(legacy.backbone.norm2.weight, torch.full((128,), 2.0))


def test_checkpoint_files_with_and_without_stage_norms(tmp_path):
    legacy = build_dformer_encoder("tiny", depths=QUICK, stage_norms=True)
    old_state = _random_state(legacy, 3)
    new_state = {k: v for k, v in old_state.items() if k not in NORM_KEYS}
    _write_official_checkpoint(tmp_path / "old.pth.tar", old_state, old_state)
    _write_official_checkpoint(tmp_path / "new.pth.tar", new_state, new_state)

    for name in ("old.pth.tar", "new.pth.tar"):
        enc = build_dformer_encoder("tiny", depths=QUICK)
        enc.load_pretrained(tmp_path / name)
        assert all(torch.equal(enc.state_dict()[k], v) for k, v in new_state.items()), name
    enc = build_dformer_encoder("tiny", depths=QUICK, stage_norms=True)
    enc.load_pretrained(tmp_path / "old.pth.tar")
    assert torch.equal(enc.norm3.bias, old_state["norm3.bias"])
    with pytest.raises(RuntimeError) as info:
        build_dformer_encoder("tiny", depths=QUICK, stage_norms=True).load_pretrained(tmp_path / "new.pth.tar")
    assert "norm0.weight" in str(info.value) and "stage_norms=False" in str(info.value)
    bad = dict(old_state, **{"norm0.bias": torch.zeros(5)})
    _write_official_checkpoint(tmp_path / "bad.pth.tar", bad, bad)
    with pytest.raises(RuntimeError, match=r"shape mismatch.*norm0\.bias: checkpoint \(5,\)"):
        build_dformer_encoder("tiny", depths=QUICK).load_pretrained(tmp_path / "bad.pth.tar")


# ------------------------------------------------------------------ timm layers
def test_stage_norms_are_timm_channels_first_layernorms():
    enc = build_dformer_encoder("tiny", depths=QUICK, stage_norms=True)
    assert all(type(getattr(enc, f"norm{i}")) is LayerNorm2d for i in range(4))
    norm = enc.norm1.double()
    rng = np.random.default_rng(0)
    with torch.no_grad():
        norm.weight.copy_(torch.from_numpy(rng.normal(size=64)))
        norm.bias.copy_(torch.from_numpy(rng.normal(size=64)))
    x = rng.normal(size=(2, 64, 3, 5)) * 3 + 1
    # the official channels_first LayerNorm formula, eps 1e-6
    u = x.mean(1, keepdims=True)
    s = ((x - u) ** 2).mean(1, keepdims=True)
    expected = norm.weight.detach().numpy()[None, :, None, None] * (x - u) / np.sqrt(s + 1e-6) \
        + norm.bias.detach().numpy()[None, :, None, None]
    with torch.no_grad():
        np.testing.assert_allclose(norm(torch.from_numpy(x)).numpy(), expected, rtol=1e-10, atol=1e-12)


def test_drop_path_statistics():
    enc = build_dformer_encoder("tiny", drop_path_rate=0.5)
    layer = enc.stages[3][1].dropout_layer  # the last block: the full rate
    assert layer.drop_prob == pytest.approx(0.5)
    x = torch.ones(4000, 2, 2, 3)
    torch.manual_seed(0)
    out = layer.train()(x)
    per_sample = out.flatten(1)
    # whole samples are dropped or kept; kept ones are scaled by 1/(1-p)
    assert set(torch.unique(per_sample).tolist()) == {0.0, 2.0}
    assert torch.all(per_sample.min(1).values == per_sample.max(1).values)
    kept = (per_sample[:, 0] > 0).double().mean().item()
    assert abs(kept - 0.5) < 4 * math.sqrt(0.25 / 4000)
    assert torch.equal(layer.eval()(x), x)


# Recorded from the implementation before the switch to timm's DropPath / LayerNorm2d
# (hand-written layers; that implementation matched the official code bit for bit in fp64):
# per stage (sum, sum of |.|, value at [1, 3, 0, 1]) in eval mode, (sum, sum of |.|) in train mode.
_BEFORE_EVAL = [(-198.03793910373068, 1685.073038025117, -0.017028373049910325),
                (14.022800580402356, 668.0520779722938, -0.11380964059599027),
                (56.076221651328225, 446.65877184883965, 0.25159004285974973),
                (-6.135122542051191, 212.95929448572633, 0.2417267606601979)]
_BEFORE_TRAIN = [(6.4740457103225, 7192.142530183901), (-1.1056615036217554, 2025.1124359297905),
                 (4.5274101492867835, 1242.5308268154756), (43.655574179711635, 738.5966745509083)]


def test_output_unchanged_by_timm_layers():
    torch.manual_seed(0)
    enc = build_dformer_encoder("tiny", drop_path_rate=0.2).double()
    g = torch.Generator().manual_seed(1)
    rgb = torch.randn(2, 3, 40, 56, generator=g, dtype=torch.float64)
    depth = torch.randn(2, 1, 40, 56, generator=g, dtype=torch.float64)
    with torch.no_grad():
        for name, p in enc.named_parameters():
            if "layer_scale" in name:
                p.fill_(0.3)  # trained-like scales, so that every block shapes the output
        evaluated = enc.eval()(rgb, depth)
        torch.manual_seed(7)
        trained = enc.train()(rgb, depth)  # drop path active, same random draws as before
    for f, (total, absolute, value) in zip(evaluated, _BEFORE_EVAL):
        assert float(f.sum()) == pytest.approx(total, rel=1e-9, abs=1e-9)
        assert float(f.abs().sum()) == pytest.approx(absolute, rel=1e-10)
        assert float(f[1, 3, 0, 1]) == pytest.approx(value, rel=1e-9)
    for f, (total, absolute) in zip(trained, _BEFORE_TRAIN):
        assert float(f.sum()) == pytest.approx(total, rel=1e-9, abs=1e-9)
        assert float(f.abs().sum()) == pytest.approx(absolute, rel=1e-10)
