"""ulrzoo.weights: where pretrained files are found, how they reach the config and the models, and the checks.

Every weight file here is made by the test in the real format and key layout (torchvision state dicts,
a SAM checkpoint for 1024 px inputs, a DFormer .pth.tar with `state_dict` + `module.backbone.` prefixes,
a timm safetensors file in the Hugging Face cache layout, a local RADIO hub repository); the caches are
temporary folders (TORCH_HOME / HF_HOME monkeypatched), so the developer's own caches play no part.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
import torchvision

from ulrzoo import weights as W
from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import ConfigError, compose, validate
from ulrzoo.inference.parts import instantiate_part
from ulrzoo.models.pretrained import reset_warn_once

from helpers.paths import REPO

CACHE_VARS = ("TORCH_HOME", "HF_HOME", "HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "XDG_CACHE_HOME", "ULRZOO_WEIGHTS")


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Empty weights dir and empty torch-hub / HF caches under tmp_path; a fresh warn-once registry."""
    for name in CACHE_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    reset_warn_once()
    (tmp_path / "weights").mkdir()
    return tmp_path


@pytest.fixture(name="over")
def over_fixture(tiny):
    """over(tmp_path, *extra): tiny() with the caches searched again (tiny() turns them off); the env fixture
    points them at tmp dirs."""
    def over(tmp_path, *extra: str) -> list[str]:
        return tiny(tmp_path) + [f"paths.weights_dir={tmp_path / 'weights'}", "weights.search_caches=true", *extra]
    return over


def build(node):
    """Instantiate a config part without its framework-only keys."""
    return instantiate_part(node)


def hub_checkpoint(tmp_path, name: str) -> Path:
    path = tmp_path / "torch" / "hub" / "checkpoints" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def hf_snapshot_file(cache: Path, repo_id: str, revision: str, name: str, data: bytes, main: bool = True) -> Path:
    """Write ``name`` the way huggingface_hub does: a blob, linked from snapshots/<revision>/, and (a download of
    the default revision) refs/main naming that revision."""
    repo = cache / ("models--" + repo_id.replace("/", "--"))
    blob = repo / "blobs" / hashlib.sha256(data).hexdigest()
    blob.parent.mkdir(parents=True, exist_ok=True)
    blob.write_bytes(data)
    link = repo / "snapshots" / revision / name
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(os.path.relpath(blob, link.parent))
    if main:
        (repo / "refs").mkdir(exist_ok=True)
        (repo / "refs" / "main").write_text(revision)
    return link


# ------------------------------------------------------------------------------------ search order
def test_search_order_weights_dir_then_torch_hub_then_hf(env):
    weights_dir = env / "weights"
    assert W.find_weight("resnet18", weights_dir) is None
    in_hub = hub_checkpoint(env, "resnet18-f37072fd.pth")
    in_hub.write_bytes(b"hub")
    found = W.locate("resnet18", weights_dir)
    assert (found.path, found.where) == (in_hub, "torch hub cache")
    assert W.find_weight("resnet18", weights_dir, search_caches=False) is None
    (weights_dir / "resnet18-f37072fd.pth").write_bytes(b"local")
    assert W.find_weight("resnet18", weights_dir) == weights_dir / "resnet18-f37072fd.pth"

    # RADIO checkpoints also live in the HF cache (nvidia/RADIO); torch hub's copy comes before it
    in_hf = hf_snapshot_file(env / "hf" / "hub", "nvidia/RADIO", "abc123", "radio_v2.5-g.pth.tar", b"hf")
    assert W.locate("radio_v2.5-g", weights_dir) == W.Located(in_hf, "Hugging Face cache")
    hub_checkpoint(env, "radio_v2.5-g.pth.tar").write_bytes(b"hub")
    assert W.locate("radio_v2.5-g", weights_dir).where == "torch hub cache"
    assert W.find_weight("radio_v2.5-g", weights_dir, search_caches=False) is None


def test_hf_cache_location_and_refs_main(env, monkeypatch):
    cache = env / "elsewhere"
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))  # wins over HF_HOME
    assert W.hf_hub_cache() == cache
    new = hf_snapshot_file(cache, "timm/resnet10t.c3_in1k", "rev_new", "model.safetensors", b"new", main=False)
    hf_snapshot_file(cache, "timm/resnet10t.c3_in1k", "rev_old", "model.safetensors", b"old", main=False)
    os.utime(new.parent, (1, 1))  # rev_new is the older folder, but refs/main names it
    (cache / "models--timm--resnet10t.c3_in1k" / "refs").mkdir()
    (cache / "models--timm--resnet10t.c3_in1k" / "refs" / "main").write_text("rev_new")
    assert W.find_weight("timm_resnet10t", env / "weights") == new
    # huggingface_hub's own lookup (try_to_load_from_cache) follows refs/main only: no ref, no file
    (cache / "models--timm--resnet10t.c3_in1k" / "refs" / "main").unlink()
    assert W.find_weight("timm_resnet10t", env / "weights") is None
    monkeypatch.delenv("HF_HUB_CACHE")
    assert W.hf_hub_cache() == env / "hf" / "hub"


def test_registry_names_and_unknown_keys():
    assert W.spec_for("resnet101").files[0] == "resnet101-63fe2227.pth"
    assert W.spec_for("resnet101").sha256_prefix == "63fe2227"
    assert W.spec_for("vgg19").files[0] == "vgg19-dcbb9e9d.pth"
    assert W.spec_for("alexnet").files[0] == "alexnet-owt-7be5be79.pth"
    assert "pt_inception-2015-12-05-6726825d.pth" in W.spec_for("fid_inception").files
    assert [W.spec_for(f"sam_{v}").files[0] for v in ("vit_b", "vit_l", "vit_h")] == [
        "sam_vit_b_01ec64.pth", "sam_vit_l_0b3195.pth", "sam_vit_h_4b8939.pth"]
    assert W.spec_for("dformer_large").files[0] == "DFormer_Large.pth.tar"
    assert W.spec_for("radio_repo").folder and W.spec_for("radio_v2.5-g").files[0] == "radio_v2.5-g.pth.tar"
    assert W.spec_for("timm_resnet18").hf_repo.startswith("timm/resnet18.")  # any timm model, offline
    with pytest.raises(ConfigError, match="unknown weights key 'resnet19'"):
        W.spec_for("resnet19")


# ------------------------------------------------------------------------------------ into the models
def test_deeplab_resnet_path_reaches_config_and_model(env, over):
    reference = torchvision.models.resnet18(weights=None)
    file = env / "weights" / "resnet18-f37072fd.pth"
    torch.save(reference.state_dict(), file)
    cfg = compose(["+pipeline=fjl", "+seg=deeplab", *over(env)])
    assert cfg.seg.encoder_weights == str(file)
    seg = build(cfg.seg)
    torch.testing.assert_close(seg.backbone.layer2[0].conv1.weight, reference.layer2[0].conv1.weight, rtol=0, atol=0)
    torch.testing.assert_close(seg.backbone.bn1.running_var, reference.bn1.running_var, rtol=0, atol=0)


def test_timm_afe_from_the_hf_cache(env, over):
    import timm
    from safetensors.torch import save

    reference = timm.create_model("resnet10t", pretrained=False)
    data = save({k: v.contiguous() for k, v in reference.state_dict().items()})
    file = hf_snapshot_file(env / "hf" / "hub", "timm/resnet10t.c3_in1k", "0123abcd", "model.safetensors", data)
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "afe=timm", *over(env)])
    assert cfg.afe.weights == str(file)
    afe = build(cfg.afe)
    torch.testing.assert_close(afe.model.conv1[0].weight, reference.conv1[0].weight, rtol=0, atol=0)
    # weights.search_caches=false: only weights_dir counts, so the AFE starts random
    assert compose(["+pipeline=ours", "+seg=deeplab", "afe=timm",
                    *over(env, "weights.search_caches=false")]).afe.weights is None


def test_sam_checkpoint_for_1024_is_resized_on_load(env, over):
    from functools import partial

    from segment_anything.modeling import ImageEncoderViT

    torch.manual_seed(0)
    dim, heads = 16, 2
    official = ImageEncoderViT(img_size=1024, patch_size=16, embed_dim=dim, depth=2, num_heads=heads, mlp_ratio=4.0,
                               out_chans=256, qkv_bias=True, norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
                               use_rel_pos=True, window_size=4, global_attn_indexes=(1,))
    with torch.no_grad():
        official.pos_embed.normal_()
        official.blocks[1].attn.rel_pos_h.normal_()
    state = {"image_encoder." + k: v for k, v in official.state_dict().items()}
    state["mask_decoder.iou_token.weight"] = torch.zeros(1, 256)  # the rest of a SAM file is ignored
    file = env / "weights" / "sam_vit_b_01ec64.pth"
    torch.save(state, file)
    assert state["image_encoder.pos_embed"].shape == (1, 64, 64, dim)

    quick = compose(["+pipeline=fjl", "+seg=sam", *over(env)])
    assert quick.seg.checkpoint is None  # the quick scale's custom ViT: no published file fits
    need = [n for n in W.needed_weights(quick, Plan.from_config(quick).config_parts) if n.config_key == "seg.checkpoint"]
    assert len(need) == 1 and need[0].key is None and not need[0].missing

    sizes = [f"scale.vit.embed_dim={dim}", f"scale.vit.num_heads={heads}", "scale.vit.depth=2",
             "scale.vit.global_attn_indexes=[1]", "scale.vit.window_size=4", "scale.vit.pretrained=sam_vit_b",
             "scale.vit.patch_size=16"]   # SAM's patches (the quick ViT's are 8 px)
    cfg = compose(["+pipeline=fjl", "+seg=sam", *over(env, *sizes)])
    assert cfg.seg.checkpoint == str(file) and cfg.seg.img_size == 32
    seg = build(cfg.seg)
    # 64x64 -> 2x2 grid, bicubic (SAM's own layout (1, h, w, D))
    expected_pos = F.interpolate(official.pos_embed.permute(0, 3, 1, 2), size=(2, 2), mode="bicubic",
                                 align_corners=False).permute(0, 2, 3, 1)
    torch.testing.assert_close(seg.encoder.pos_embed, expected_pos)
    # the global block's rel-pos table: 2*64-1 -> 2*2-1 entries, linear along the table
    table = official.blocks[1].attn.rel_pos_h
    expected_rel = F.interpolate(table.t()[None], size=3, mode="linear", align_corners=False)[0].t()
    torch.testing.assert_close(seg.encoder.blocks[1].attn.rel_pos_h, expected_rel)
    torch.testing.assert_close(seg.encoder.blocks[0].attn.qkv.weight, official.blocks[0].attn.qkv.weight,
                               rtol=0, atol=0)


def test_dformer_pth_tar_with_state_dict_and_prefixes(env, over):
    from ulrzoo.models.dformer import build_dformer_encoder

    torch.manual_seed(1)
    encoder = build_dformer_encoder("tiny", [1, 1, 2, 1], 0.0)
    file = env / "weights" / "DFormer_Tiny.pth.tar"
    torch.save({"state_dict": {"module.backbone." + k: v for k, v in encoder.state_dict().items()}, "epoch": 300},
               file)
    cfg = compose(["+pipeline=fjl", "+seg=dformer", *over(env, "scale.dformer.pretrained=dformer_tiny")])
    assert cfg.seg.checkpoint == str(file)
    seg = build(cfg.seg)
    for key, value in encoder.state_dict().items():
        torch.testing.assert_close(seg.backbone.state_dict()[key], value, rtol=0, atol=0)
    assert compose(["+pipeline=fjl", "+seg=dformer", *over(env)]).seg.checkpoint is None  # custom depths: n/a


FAKE_RADIO_HUBCONF = textwrap.dedent('''
    dependencies = ["torch"]
    import torch
    from torch import nn


    class TinyRadio(nn.Module):
        patch_size = 14

        def __init__(self):
            super().__init__()
            self.embed = nn.Conv2d(3, 8, kernel_size=14, stride=14)
            self.seen = []

        def forward(self, x):
            self.seen.append(tuple(x.shape[-2:]))
            tokens = self.embed(x).flatten(2).transpose(1, 2)
            return tokens.mean(1), tokens


    def radio_model(version="", progress=True, **kwargs):
        model = TinyRadio()
        model.load_state_dict(torch.load(version, map_location="cpu", weights_only=True))
        return model
''')


def test_radio_local_repo_and_checkpoint_at_paper_scale(env):
    repo = env / "weights" / "RADIO"
    repo.mkdir()
    (repo / "hubconf.py").write_text(FAKE_RADIO_HUBCONF)
    torch.manual_seed(2)
    embed = torch.nn.Conv2d(3, 8, kernel_size=14, stride=14)
    checkpoint = env / "weights" / "radio_v2.5-g.pth.tar"
    torch.save({"embed." + k: v for k, v in embed.state_dict().items()}, checkpoint)
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "scale=paper", f"paths.weights_dir={env / 'weights'}"])
    assert (cfg.afe.repo_dir, cfg.afe.checkpoint, cfg.afe.allow_random) == (str(repo), str(checkpoint), False)
    afe = build(cfg.afe)
    torch.testing.assert_close(afe.model.embed.weight, embed.weight, rtol=0, atol=0)
    x = torch.rand(1, 3, 30, 40)
    out = afe(x)
    assert afe.model.seen == [(28, 42)]  # RADIO-g's 14 px patch: sides resized to multiples of 14
    with torch.no_grad():
        expected = embed(F.interpolate(x, size=(28, 42), mode="bilinear", align_corners=False))
    torch.testing.assert_close(out, expected)


def test_test_metrics_get_the_lpips_backbone(env, over):
    from ulrzoo.train.run import build_module

    alexnet = torchvision.models.alexnet(weights=None)
    file = env / "weights" / "alexnet-owt-7be5be79.pth"
    torch.save({k: v for k, v in alexnet.state_dict().items() if k.startswith("features.")}, file)
    cfg = compose(["+pipeline=sr_pretrain", "+seg=deeplab", *over(env)])
    assert cfg.metrics.lpips_weights == str(file) and cfg.metrics.fid_weights is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        module = build_module(cfg, {})
    lpips = module.test_metrics.image._nets["lpips"]
    assert lpips is not None and module.test_metrics.image._nets["fid"] is None
    torch.testing.assert_close(lpips.net.net.slice1[0].weight, alexnet.features[0].weight, rtol=0, atol=0)


# ------------------------------------------------------------------------------------ the checks
PAPER_MAIN_FILES = ["resnet101-63fe2227.pth", "RADIO", "radio_v2.5-g.pth.tar", "alexnet-owt-7be5be79.pth",
                    "weights-inception-2015-12-05-6726825d.pth"]


def test_paper_scale_missing_files_are_one_config_error(env):
    paper = ["+pipeline=ours", "+seg=deeplab", "scale=paper", f"paths.weights_dir={env / 'weights'}",
             "weights.search_caches=false"]
    cfg = compose(paper)
    assert cfg.seg.encoder_weights is None  # the resolver never hands a model a path that is not there
    with pytest.raises(ConfigError) as error:
        validate(cfg)
    message = str(error.value)
    assert message.startswith(f"{len(PAPER_MAIN_FILES)} pretrained file(s) missing")
    for name in PAPER_MAIN_FILES:
        assert str(env / "weights" / name) in message
    assert "https://download.pytorch.org/models/resnet101-63fe2227.pth" in message
    assert "weights.allow_random=true" in message

    (env / "weights" / "resnet101-63fe2227.pth").write_bytes(b"present")  # a found file drops off the list
    with pytest.raises(ConfigError) as error:
        validate(compose(paper))
    assert "resnet101" not in str(error.value) and str(error.value).startswith("4 pretrained")

    with warnings.catch_warnings(record=True) as caught:  # allowed: a warning instead, no error
        warnings.simplefilter("always")
        validate(compose([*paper, "weights.allow_random=true"]))
    assert len(caught) == 1 and "radio_v2.5-g" in str(caught[0].message)


def test_quick_scale_warns_exactly_once_and_models_stay_quiet(env, over):
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "afe=timm", *over(env, "weights.search_caches=false")])
    assert cfg.seg.encoder_weights is None and cfg.afe.weights is None and cfg.metrics.lpips_weights is None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        validate(cfg)
        build(cfg.seg), build(cfg.afe)
        validate(cfg)  # the same run checked again (e.g. its stages) repeats nothing
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1, messages
    for key in ("resnet18", "timm_resnet10t", "alexnet", "fid_inception"):
        assert f"- {key} (" in messages[0]
    assert "RANDOM" in messages[0]


# ------------------------------------------------------------------------------------ the CLI
def _cli(env, *args: str) -> subprocess.CompletedProcess:
    child_env = {k: v for k, v in os.environ.items() if k not in CACHE_VARS}
    child_env.update(TORCH_HOME=str(env / "torch"), HF_HOME=str(env / "hf"))
    return subprocess.run([sys.executable, "-m", "ulrzoo", "weights", *args], capture_output=True, text=True,
                          timeout=120, cwd=REPO, env=child_env)


def _block(out: str, key: str) -> str:
    """The lines the CLI prints for ``key`` (its status line and the indented lines below it)."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("[") and line.split()[1] == key)
    end = next((j for j in range(start + 1, len(lines)) if not lines[j].startswith("    ")), len(lines))
    return "\n".join(lines[start:end])


def test_cli_lists_found_and_missing_with_sha256_and_exit_codes(env):
    data = os.urandom(3000)
    (env / "weights" / "resnet18-f37072fd.pth").write_bytes(data)
    hub_checkpoint(env, "vgg11-8a719046.pth").write_bytes(b"vgg bytes")
    quick = _cli(env, "+pipeline=ours", "+seg=deeplab", f"paths.weights_dir={env / 'weights'}")
    assert quick.returncode == 0, quick.stderr
    found = _block(quick.stdout, "resnet18")
    assert found.startswith("[found]") and str(env / "weights" / "resnet18-f37072fd.pth") in found
    assert f"sha256:    {hashlib.sha256(data).hexdigest()}" in found and "3000 bytes" in found
    assert "WARNING" in found and "f37072fd" in found  # not torchvision's file: the published prefix differs
    vgg = _block(quick.stdout, "vgg11")  # ours' SR comes from the sr_pretrain stage: its VGG, in torch hub's cache
    assert "stage sr_pretrain" in vgg and "torch hub cache" in vgg
    assert hashlib.sha256(b"vgg bytes").hexdigest() in vgg
    missing = _block(quick.stdout, "alexnet")
    assert missing.startswith("[missing]") and str(env / "weights" / "alexnet-owt-7be5be79.pth") in missing
    assert "https://download.pytorch.org/models/alexnet-owt-7be5be79.pth" in missing

    paper = _cli(env, "+pipeline=fjl", "+seg=deeplab", "scale=paper", f"paths.weights_dir={env / 'weights'}",
                 "weights.search_caches=false")
    assert paper.returncode == 1
    assert _block(paper.stdout, "resnet101").startswith("[MISSING]")
    assert "a required file is missing" in paper.stderr


def test_cli_all_lists_the_registry(env, capsys):
    from ulrzoo.cli.weights import main as weights_main

    assert weights_main(["all=true", "hash=false", f"paths.weights_dir={env / 'weights'}"]) == 0
    out = capsys.readouterr().out
    for key, spec in W.REGISTRY.items():
        block = _block(out, key)
        assert block.startswith("[missing]") and spec.source in block and spec.used_by in block


def test_cli_takes_the_old_flags_for_one_release_with_a_warning(env, capsys):
    from ulrzoo.cli.weights import main as weights_main

    assert weights_main(["all=true", "hash=false", f"paths.weights_dir={env / 'weights'}"]) == 0
    new = capsys.readouterr().out
    assert weights_main(["--all", "--no-hash", f"paths.weights_dir={env / 'weights'}"]) == 0
    captured = capsys.readouterr()
    assert captured.out == new
    assert captured.err.splitlines() == ["warning: --all is deprecated; use all=true",
                                         "warning: --no-hash is deprecated; use hash=false"]


def test_listed_timm_entry_matches_timms_pretrained_config():
    # the listed entry is written out (no timm import at start-up); it must agree with timm's own config
    assert W.REGISTRY["timm_resnet10t"] == W.registry._timm_spec("resnet10t")
