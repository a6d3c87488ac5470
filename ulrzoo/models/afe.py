"""Frozen feature extractors for the feature and perceptual losses (VGG, any timm model, RADIO).

Every extractor takes RGB (B, 3, H, W) in [0, 1], normalizes it the way its network expects,
and returns features (B, C, h, w) in NCHW. Its parameters never train and it stays in eval
mode even when a parent module calls ``.train()``, but gradients flow back to the input:
these are loss networks. Weights come only from local files (nothing downloads); a missing
file raises ``FileNotFoundError`` or, with ``allow_random=True``, warns once and keeps random
weights.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ulrzoo.models.norm import IMAGENET_MEAN, IMAGENET_STD
from ulrzoo.models.pretrained import load_state_dict_file, resolve_weights_file, warn_once
from ulrzoo.models.segmenter import Segmenter

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "FeatureExtractor",
    "VGGFeatures",
    "vgg_layer_indices",
    "TimmFeatures",
    "tokens_to_nchw",
    "RadioFeatures",
]



class FeatureExtractor(nn.Module):
    """Base class: a frozen, always-eval network mapping RGB [0, 1] (B, 3, H, W) to features (B, C, h, w).

    Subclasses build their modules, then call ``self._freeze()``. ``out_channels`` is the feature
    width when known (None otherwise).
    """

    out_channels: int | None = None

    def __init__(self, mean: tuple[float, ...] = IMAGENET_MEAN, std: tuple[float, ...] = IMAGENET_STD) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, -1, 1, 1), persistent=False)

    def _freeze(self) -> None:
        for param in self.parameters():
            param.requires_grad_(False)
        super().train(False)

    def train(self, mode: bool = True) -> FeatureExtractor:
        """Ignore ``mode``: a loss network stays in eval mode (fixed BatchNorm statistics, no dropout)."""
        return super().train(False)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """RGB [0, 1] -> the network's normalized input."""
        return (x - self.mean) / self.std

    def _check_input(self, x: torch.Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"{type(self).__name__} expects RGB images (B, 3, H, W) in [0, 1], got shape {tuple(x.shape)}.")
        if not x.is_floating_point():
            raise ValueError(f"{type(self).__name__} expects a float tensor in [0, 1], got dtype {x.dtype}.")

    def extract(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """RGB (B, 3, H, W) in [0, 1] -> features (B, C, h, w)."""
        self._check_input(x)
        return self.extract(x)


def _load_exactly(module: nn.Module, state: dict[str, torch.Tensor], file: Path, what: str) -> None:
    """Load ``state`` into ``module``: every key present with its shape, no extra key; else a KeyError saying which."""
    wanted = module.state_dict()
    missing = [k for k in wanted if k not in state]
    unexpected = [k for k in state if k not in wanted]
    wrong = [f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in wanted.items()
             if k in state and state[k].shape != v.shape]
    if missing or unexpected or wrong:
        raise KeyError(f"'{file}' does not match {what}: missing {len(missing)} keys {missing[:5]}, unexpected "
                       f"{len(unexpected)} {unexpected[:5]}, wrong shapes {len(wrong)} {wrong[:5]}.")
    module.load_state_dict(state)


# ---------------------------------------------------------------------------------------- VGG
_VGG_CFG_KEYS = {"vgg11": "A", "vgg13": "B", "vgg16": "D", "vgg19": "E"}


def _vgg_features(arch: str) -> nn.Sequential:
    """torchvision's VGG ``features`` stack for ``arch`` (no classifier: it is 120M unused parameters)."""
    from torchvision.models.vgg import cfgs, make_layers

    if arch not in _VGG_CFG_KEYS:
        raise ValueError(f"VGGFeatures: unknown arch '{arch}'; choose one of {sorted(_VGG_CFG_KEYS)}.")
    features = make_layers(cfgs[_VGG_CFG_KEYS[arch]], batch_norm=False)
    for module in features.modules():  # torchvision VGG's own initialisation of the convolutions
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(module.bias)
    return features


def _name_vgg_layers(features: nn.Sequential) -> dict[str, int]:
    names: dict[str, int] = {}
    block, conv = 1, 0
    for index, module in enumerate(features):
        if isinstance(module, nn.Conv2d):
            conv += 1
            names[f"conv{block}_{conv}"] = index
        elif isinstance(module, nn.ReLU):
            names[f"relu{block}_{conv}"] = index
        elif isinstance(module, nn.MaxPool2d):
            names[f"pool{block}"] = index
            block, conv = block + 1, 0
    return names


def vgg_layer_indices(arch: str = "vgg19") -> dict[str, int]:
    """Layer name -> index in ``torchvision.models.<arch>().features``.

    Names: ``convB_L`` (L-th conv of block B, before its ReLU), ``reluB_L`` and ``poolB``,
    counted from torchvision's configuration of ``arch``. vgg19: conv5_4 -> 34, so
    ``features[:35]`` ends right after it (ESRGAN's perceptual layer).
    """
    return _name_vgg_layers(_vgg_features(arch))


class VGGFeatures(FeatureExtractor):
    """torchvision VGG ``features`` truncated right after ``layer``, ImageNet-normalized input.

    Args:
        arch: vgg11 | vgg13 | vgg16 | vgg19.
        layer: ``convB_L`` (output before its ReLU, the ESRGAN choice), ``reluB_L`` or ``poolB``.
        weights: local torchvision VGG state dict (e.g. ``vgg19-dcbb9e9d.pth``); only ``features.*``
            keys are used. None: random initialisation on purpose, no warning (a run's missing files are
            reported once by ``ulrzoo.config.validation.check_weights``).
        allow_random: when ``weights`` is given but missing, warn once instead of raising.
    """

    def __init__(self, arch: str = "vgg19", layer: str = "conv5_4", weights: str | os.PathLike | None = None,
                 allow_random: bool = True) -> None:
        super().__init__(IMAGENET_MEAN, IMAGENET_STD)
        full = _vgg_features(arch)
        names = _name_vgg_layers(full)
        if layer not in names:
            raise ValueError(f"VGGFeatures: {arch} has no layer '{layer}'; known layers: {list(names)}.")
        self.arch, self.layer = arch, layer
        self.features = full[: names[layer] + 1]  # keeps torchvision's indices as module names
        self.out_channels = [m.out_channels for m in self.features if isinstance(m, nn.Conv2d)][-1]

        file = resolve_weights_file(
            weights, owner=type(self).__name__, what=f"torchvision {arch} weights",
            how_to_get=(f"Get torchvision's ImageNet {arch} state dict (e.g. vgg19-dcbb9e9d.pth from "
                        "https://download.pytorch.org/models/) and put it in paths.weights_dir."),
            allow_random=allow_random,
        )
        if file is not None:
            self._load(file, all_keys=set(full.state_dict()))
        self._freeze()

    def _load(self, file: Path, all_keys: set[str]) -> None:
        state = load_state_dict_file(file, owner=type(self).__name__)
        if any(k.startswith("features.") for k in state):
            state = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
        wanted = self.features.state_dict()  # the truncated stack needs only the first layers' weights
        _load_exactly(self.features, {k: v for k, v in state.items() if k in wanted or k not in all_keys},
                      file, f"torchvision {self.arch} features ('features.N.*' keys)")

    def extract(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(self.normalize(x))


# ---------------------------------------------------------------------------------------- timm
def tokens_to_nchw(tokens: torch.Tensor, grid: tuple[int, int] | None = None, num_prefix_tokens: int = 0) -> torch.Tensor:
    """ViT tokens (B, N, C) -> feature map (B, C, h, w), dropping the first ``num_prefix_tokens`` (class/register).

    ``grid`` is (h, w); None means a square grid.
    """
    if tokens.ndim != 3:
        raise ValueError(f"tokens must be (B, N, C), got shape {tuple(tokens.shape)}")
    spatial = tokens[:, num_prefix_tokens:]
    batch, count, channels = spatial.shape
    if grid is None:
        side = math.isqrt(count)
        if side * side != count:
            raise ValueError(f"{count} spatial tokens do not form a square grid; pass grid=(h, w).")
        grid = (side, side)
    if grid[0] * grid[1] != count:
        raise ValueError(f"{count} spatial tokens (after {num_prefix_tokens} prefix tokens) do not fill a "
                         f"{grid[0]}x{grid[1]} grid.")
    return spatial.transpose(1, 2).reshape(batch, channels, grid[0], grid[1])


def _as_size(size: int | tuple[int, int] | list[int] | None) -> tuple[int, int] | None:
    if size is None:
        return None
    if isinstance(size, int):
        return (size, size)
    return (int(size[0]), int(size[1]))


class TimmFeatures(FeatureExtractor):
    """Any timm model's ``forward_features`` as NCHW features, with its pretrained_cfg normalization.

    Args:
        model_name: timm model name (built with ``pretrained=False``; nothing downloads).
        weights: local .pth/.bin/.safetensors state dict for that model. None: random on purpose, no warning.
        allow_random: when ``weights`` is given but missing, warn once instead of raising.
        input_size: resize the input (bilinear) to this side or (h, w) first. None: keep the input
            size, except for a ViT with a fixed image size, which is resized to that size.
        **model_kwargs: passed to ``timm.create_model`` (e.g. ``img_size``, ``dynamic_img_size``).
    """

    def __init__(self, model_name: str, weights: str | os.PathLike | None = None, allow_random: bool = True,
                 input_size: int | tuple[int, int] | None = None, **model_kwargs: Any) -> None:
        import timm

        model_kwargs.pop("pretrained", None)  # never download
        try:
            model = timm.create_model(model_name, pretrained=False, **model_kwargs)
        except RuntimeError as error:
            raise ValueError(f"TimmFeatures: timm cannot build '{model_name}' with {model_kwargs}: {error}") from error
        cfg = getattr(model, "pretrained_cfg", None) or {}
        super().__init__(tuple(cfg.get("mean", IMAGENET_MEAN)), tuple(cfg.get("std", IMAGENET_STD)))
        self.model_name = model_name
        self.model = model
        self.num_prefix_tokens = int(getattr(model, "num_prefix_tokens", 0))
        self.out_channels = getattr(model, "num_features", None)
        self.input_size = _as_size(input_size)
        patch_embed = getattr(model, "patch_embed", None)
        if self.input_size is None and getattr(patch_embed, "strict_img_size", False):
            self.input_size = _as_size(tuple(patch_embed.img_size))

        file = resolve_weights_file(
            weights, owner=type(self).__name__, what=f"timm '{model_name}' weights",
            how_to_get=("Save that model's state dict (.pth/.bin/.safetensors, e.g. from the Hugging Face Hub "
                        f"timm/{model_name}) on a machine with internet and put it in paths.weights_dir."),
            allow_random=allow_random,
        )
        if file is not None:
            self._load(file)
        self._freeze()

    def _load(self, file: Path) -> None:
        state = load_state_dict_file(file, owner=type(self).__name__)
        classifier = (getattr(self.model, "pretrained_cfg", None) or {}).get("classifier", "head")
        heads = (classifier,) if isinstance(classifier, str) else tuple(classifier)
        # A classification head absent from the model (num_classes=0) is fine; anything else must match.
        own_keys = set(self.model.state_dict())
        head_prefixes = tuple(h + "." for h in heads)
        state = {k: v for k, v in state.items() if k in own_keys or not k.startswith(head_prefixes)}
        _load_exactly(self.model, state, file, f"timm '{self.model_name}'")

    def _grid(self, size: tuple[int, int]) -> tuple[int, int] | None:
        patch_embed = getattr(self.model, "patch_embed", None)
        if patch_embed is not None and hasattr(patch_embed, "dynamic_feat_size"):
            return tuple(patch_embed.dynamic_feat_size(size))
        patch = getattr(patch_embed, "patch_size", None)
        if patch is not None:
            patch = _as_size(tuple(patch) if not isinstance(patch, int) else patch)
            return (size[0] // patch[0], size[1] // patch[1])
        return None

    def extract(self, x: torch.Tensor) -> torch.Tensor:
        if self.input_size is not None and tuple(x.shape[-2:]) != self.input_size:
            x = F.interpolate(x, size=self.input_size, mode="bilinear", align_corners=False)
        features = self.model.forward_features(self.normalize(x))
        if isinstance(features, (tuple, list)):
            features = features[-1]
        if features.ndim == 3:  # ViT-style tokens (B, N, C)
            return tokens_to_nchw(features, self._grid(tuple(x.shape[-2:])), self.num_prefix_tokens)
        if features.ndim == 4:
            if getattr(self.model, "output_fmt", "NCHW") == "NHWC":  # e.g. Swin
                features = features.permute(0, 3, 1, 2)
            return features
        raise ValueError(f"TimmFeatures: '{self.model_name}'.forward_features gave shape {tuple(features.shape)}, "
                         "expected (B, C, h, w) or (B, N, C).")


# ---------------------------------------------------------------------------------------- RADIO
_RADIO_HELP = (
    "Clone https://github.com/NVlabs/RADIO to a local folder and pass it as repo_dir, and download the "
    "checkpoint (e.g. radio_v2.5-g from https://huggingface.co/nvidia/RADIO) and pass its path as checkpoint."
)


class _RandomRadioStandIn(nn.Module):
    """Random ViT with RADIO's interface ((summary, spatial tokens)), used only when allow_random=True."""

    def __init__(self, patch_size: int) -> None:
        super().__init__()
        import timm

        self.patch_size = patch_size
        self.vit = timm.create_model("vit_tiny_patch16_224", pretrained=False, patch_size=patch_size,
                                     img_size=patch_size * 16, dynamic_img_size=True, num_classes=0)
        self.embed_dim = self.vit.num_features

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = self.vit.forward_features(x)
        prefix = self.vit.num_prefix_tokens
        return tokens[:, 0], tokens[:, prefix:]


def _guess_patch(version: str, patch_size: int | None) -> int:
    """RADIO's patch: the forced one, else 14 for the ViT-g versions (``...-g``), else 16."""
    return int(patch_size or (14 if version.endswith("-g") else 16))


class RadioFeatures(FeatureExtractor):
    """RADIO (NVlabs) spatial features from a local clone of its hub repository, as NCHW.

    Args:
        repo_dir: local clone of https://github.com/NVlabs/RADIO (holding ``hubconf.py``). None (no clone
            found, see ulrzoo.weights): the random stand-in when ``allow_random``, else FileNotFoundError.
        checkpoint: local RADIO checkpoint file (passed to the hub entry as ``version``). None with
            ``allow_random=True``: the random stand-in (resolving a name could try to download). None with
            ``allow_random=False``: the hub resolves ``version`` by name through torch.hub's cache, which
            works offline only when the cache already holds that checkpoint.
        version: RADIO version name (``radio_v2.5-g`` is the paper's AFE), used when checkpoint is None
            and to guess the patch size (14 for ``-g``, 16 otherwise) when the model does not say.
        patch_size: force the patch size (input sides are resized to its multiples).
        allow_random: when repo_dir or checkpoint is missing, warn once and use a small RANDOM ViT
            stand-in with RADIO's interface instead of raising ``FileNotFoundError``.

    RADIO normalizes its input inside, so this class passes RGB [0, 1] through unchanged.
    ``out_channels`` is read from the model when it exposes ``embed_dim``, else set at the first forward.
    """

    def __init__(self, repo_dir: str | os.PathLike | None, checkpoint: str | os.PathLike | None = None,
                 version: str = "radio_v2.5-g", patch_size: int | None = None, allow_random: bool = False) -> None:
        super().__init__((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        owner = type(self).__name__
        guessed_patch = _guess_patch(version, patch_size)
        if repo_dir is None or (checkpoint is None and allow_random):
            # Nothing to load on purpose (ulrzoo.weights already reported what is missing): stay quiet.
            if repo_dir is None and not allow_random:
                raise FileNotFoundError(f"{owner}: repo_dir is None; pass a local RADIO clone. {_RADIO_HELP}")
            self._setup(_RandomRadioStandIn(guessed_patch), version, patch_size)
            return
        repo = Path(os.path.expanduser(os.fspath(repo_dir)))
        problem = None
        if not (repo / "hubconf.py").is_file():
            problem = f"{owner}: no RADIO hub repository at '{repo}' (no hubconf.py there). {_RADIO_HELP}"
        elif checkpoint is not None and not Path(os.path.expanduser(os.fspath(checkpoint))).is_file():
            problem = f"{owner}: RADIO checkpoint not found at '{checkpoint}'. {_RADIO_HELP}"
        if problem is not None:
            if not allow_random:
                raise FileNotFoundError(problem + " (Or set allow_random=True for a random stand-in.)")
            warn_once((owner, str(checkpoint if (repo / "hubconf.py").is_file() else repo)),
                      problem + " Using a RANDOM ViT stand-in instead (allow_random=True).")
            model: nn.Module = _RandomRadioStandIn(guessed_patch)
        else:
            hub_version = os.path.expanduser(os.fspath(checkpoint)) if checkpoint is not None else version
            model = torch.hub.load(str(repo), "radio_model", source="local", version=hub_version,
                                   progress=False, skip_validation=True)
        self._setup(model, version, patch_size)

    def _setup(self, model: nn.Module, version: str, patch_size: int | None) -> None:
        self.model = model
        self.version = version
        self.patch_size = int(patch_size or getattr(model, "patch_size", None) or _guess_patch(version, None))
        # A windowed (ViTDet) RADIO needs sides in multiples of min_resolution_step, not just the patch.
        step = getattr(model, "min_resolution_step", None) if patch_size is None else None
        self.resolution_step = int(step) if isinstance(step, int) and step > 0 else self.patch_size
        width = getattr(model, "embed_dim", None) or getattr(getattr(model, "model", None), "embed_dim", None)
        self.out_channels = int(width) if isinstance(width, int) else None
        self._freeze()

    def _target_size(self, height: int, width: int) -> tuple[int, int]:
        step = self.resolution_step
        return (max(step, round(height / step) * step), max(step, round(width / step) * step))

    def extract(self, x: torch.Tensor) -> torch.Tensor:
        size = self._target_size(x.shape[-2], x.shape[-1])
        if tuple(x.shape[-2:]) != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        output = self.model(x)
        spatial = output.features if hasattr(output, "features") else output[1]
        if spatial.ndim == 3:
            grid = (size[0] // self.patch_size, size[1] // self.patch_size)
            spatial = tokens_to_nchw(spatial, grid, 0)
        elif spatial.ndim != 4:
            raise ValueError(f"RadioFeatures: unexpected spatial output shape {tuple(spatial.shape)}.")
        if self.out_channels is None:
            self.out_channels = int(spatial.shape[1])
        return spatial


class SegmenterFeatures(FeatureExtractor):
    """``afe=hr_seg``: a segmenter's encoder (its ``features``: RGB [0, 1] -> deepest encoder features), frozen.

    ``segmenter`` is built from the run's seg config; the run loads the ``from_stage`` stage's seg weights
    into it (``ulrzoo.train.run.build_module``). The segmenter normalizes its own input.
    """

    def __init__(self, segmenter: nn.Module, from_stage: str = "hr_seg") -> None:
        super().__init__()
        if not isinstance(segmenter, Segmenter):
            raise TypeError(f"SegmenterFeatures: {type(segmenter).__name__} is not a Segmenter (ulrzoo.models.segmenter: "
                            "forward(x, depth=None), features(x), rgb_only); deeplab, sam and dformer are")
        self.segmenter, self.from_stage = segmenter, from_stage
        self._freeze()

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return x

    def extract(self, x: torch.Tensor) -> torch.Tensor:
        return self.segmenter.features(x)
