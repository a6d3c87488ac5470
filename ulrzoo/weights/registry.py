"""Every pretrained file ulrzoo knows: key -> WeightSpec (file names, what it is, which config uses it, where
to get it). ``timm_<model>`` keys beyond the listed ones are built on demand from timm's pretrained config."""

from __future__ import annotations

import re
from dataclasses import dataclass

from ulrzoo.core.errors import ConfigError

_TORCHVISION = "https://download.pytorch.org/models/"


@dataclass(frozen=True)
class WeightSpec:
    """One pretrained file (or folder) ulrzoo can use.

    ``files``: accepted names, the first is the canonical one; searched in ``weights_dir`` and torch hub's
    checkpoint cache. ``hf_repo``/``hf_files``: where it sits in the Hugging Face hub cache.
    ``folder``: a folder (a code clone) that must hold ``marker``; ``hub_repo_dir`` is torch hub's clone
    folder name for it. ``hash_in_name``: the canonical name ends in a sha256 prefix (torch hub convention).
    """

    key: str
    files: tuple[str, ...]
    what: str
    used_by: str
    source: str
    hf_repo: str | None = None
    hf_files: tuple[str, ...] = ()
    folder: bool = False
    marker: str | None = None
    hub_repo_dir: str | None = None
    sha256: str | None = None
    hash_in_name: bool = False

    @property
    def sha256_prefix(self) -> str | None:
        """The published sha256 (or its prefix from the canonical file name), None when unknown."""
        if self.sha256:
            return self.sha256
        if self.hash_in_name:
            match = re.search(r"-([a-f0-9]{6,})\.", self.files[0])
            return match.group(1) if match else None
        return None


def _torchvision(key: str, file: str, what: str, used_by: str) -> WeightSpec:
    return WeightSpec(key, (file,), what, used_by, _TORCHVISION + file, hash_in_name=True)


def _build_registry() -> dict[str, WeightSpec]:
    specs: list[WeightSpec] = []
    for depth, file in ((18, "resnet18-f37072fd.pth"), (34, "resnet34-b627a593.pth"), (50, "resnet50-0676ba61.pth"),
                        (101, "resnet101-63fe2227.pth"), (152, "resnet152-394f9c45.pth")):
        specs.append(_torchvision(f"resnet{depth}", file, f"torchvision ResNet-{depth} ImageNet (IMAGENET1K_V1)",
                                  f"seg=deeplab (seg.encoder_weights) when scale.resnet_depth={depth}"))
    for arch, file in (("vgg11", "vgg11-8a719046.pth"), ("vgg13", "vgg13-19584684.pth"),
                       ("vgg16", "vgg16-397923af.pth"), ("vgg19", "vgg19-dcbb9e9d.pth")):
        specs.append(_torchvision(arch, file, f"torchvision {arch.upper()} ImageNet (perceptual / feature loss)",
                                  f"afe=vgg (afe.weights) when scale.vgg.arch={arch}; the sr_pretrain stage"))
    specs.append(_torchvision(
        "alexnet", "alexnet-owt-7be5be79.pth",
        "torchvision AlexNet ImageNet: the LPIPS v0.1 backbone (its linear layers ship inside torchmetrics)",
        "metrics.lpips_weights (test metrics of every pipeline with an SR step)"))
    specs.append(WeightSpec(
        "fid_inception", ("weights-inception-2015-12-05-6726825d.pth", "pt_inception-2015-12-05-6726825d.pth"),
        "InceptionV3 (TF 2015-12-05) for FID, torch-fidelity's conversion (pytorch-fid's pt_inception file "
        "has the same layout)", "metrics.fid_weights (needs the torch-fidelity package)",
        "https://github.com/toshas/torch-fidelity/releases/download/v0.2.0/weights-inception-2015-12-05-6726825d.pth"))
    for variant, file in (("vit_b", "sam_vit_b_01ec64.pth"), ("vit_l", "sam_vit_l_0b3195.pth"),
                          ("vit_h", "sam_vit_h_4b8939.pth")):
        specs.append(WeightSpec(
            f"sam_{variant}", (file,), f"Segment Anything ViT-{variant[-1].upper()} checkpoint",
            f"seg=sam (seg.checkpoint) when scale.vit.variant={variant} with the variant's own sizes",
            "https://dl.fbaipublicfiles.com/segment_anything/" + file))
    for variant in ("tiny", "small", "base", "large"):
        name = variant.capitalize()
        specs.append(WeightSpec(
            f"dformer_{variant}", (f"DFormer_{name}.pth.tar",), f"DFormer-{name} ImageNet-pretrained RGB-D encoder",
            f"seg=dformer (seg.checkpoint) when scale.dformer.variant={variant} with the official depths",
            "the 'pretrained' ImageNet weights linked from https://github.com/VCIP-RGBD/DFormer (README)"))
    specs.append(WeightSpec(
        "radio_repo", ("RADIO",), "a local clone of NVlabs/RADIO (the torch hub code: hubconf.py)",
        "afe=radio / afe=agglomerative at scale=paper (afe.repo_dir)",
        "git clone https://github.com/NVlabs/RADIO (into weights_dir/RADIO)",
        folder=True, marker="hubconf.py", hub_repo_dir="NVlabs_RADIO_main"))
    for size in ("b", "l", "h", "g"):
        version = f"radio_v2.5-{size}"
        specs.append(WeightSpec(
            version, (f"{version}.pth.tar",), f"RADIOv2.5-{size.upper()} checkpoint (AM-RADIO, NVlabs)",
            f"afe.checkpoint when afe.version={version}" + (" (the paper's AFE, scale=paper)" if size == "g" else ""),
            f"https://huggingface.co/nvidia/RADIO/resolve/main/{version}.pth.tar",
            hf_repo="nvidia/RADIO", hf_files=(f"{version}.pth.tar",)))
    # timm's default pretrained tag for resnet10t is c3_in1k (timm.list_pretrained('resnet10t*'))
    specs.append(_timm_entry("resnet10t", "timm/resnet10t.c3_in1k", "resnet10t_176_c3-f3215ab1.pth"))
    return {spec.key: spec for spec in specs}


def _timm_spec(model_name: str) -> WeightSpec:
    """The spec of timm's default pretrained weights for ``model_name`` (``name`` or ``name.tag``), offline."""
    import timm

    cfg = timm.models.get_pretrained_cfg(model_name)
    if cfg is None:
        raise KeyError(f"timm has no pretrained weights for '{model_name}' (timm.list_pretrained('{model_name}*'))")
    legacy = cfg.url.rsplit("/", 1)[-1] if isinstance(cfg.url, str) and cfg.url else None
    return _timm_entry(model_name, cfg.hf_hub_id or f"timm/{model_name}", legacy)


def _timm_entry(model_name: str, hf_id: str, legacy_file: str | None) -> WeightSpec:
    tagged = hf_id.split("/")[-1]
    files = [f"{tagged}.safetensors", f"{tagged}.pth", f"{tagged}.bin"]
    if legacy_file:  # the older release file timm can also load (torch hub caches it under this name)
        files.append(legacy_file)
    return WeightSpec(
        f"timm_{model_name}", tuple(files), f"timm '{model_name}' ImageNet weights ({hf_id})",
        f"afe=timm (afe.weights) when afe.model_name={model_name}"
        # Only when asked for: the quick AFE of `ours` is the hr_seg stage's segmenter (afe=hr_seg).
        + ("; afe=timm's default model" if model_name == "resnet10t" else ""),
        f"https://huggingface.co/{hf_id} (model.safetensors; or timm.create_model('{model_name}', pretrained=True) "
        "on a machine with internet fills the Hugging Face cache)",
        hf_repo=hf_id, hf_files=("model.safetensors", "pytorch_model.bin"))


REGISTRY: dict[str, WeightSpec] = _build_registry()


def known_keys() -> list[str]:
    """The registry's keys (``timm_<model>`` works for any timm model with pretrained weights, too)."""
    return list(REGISTRY)


def spec_for(key: str) -> WeightSpec:
    """The spec of ``key``; a ``timm_<model>`` key outside the registry is built from timm's pretrained config."""
    if key in REGISTRY:
        return REGISTRY[key]
    if key.startswith("timm_"):
        try:
            return _timm_spec(key[len("timm_"):])
        except (KeyError, RuntimeError) as error:
            raise ConfigError(f"weights key '{key}': {error}") from error
    raise ConfigError(f"unknown weights key '{key}'; known: {', '.join(known_keys())}, or timm_<model name>")


