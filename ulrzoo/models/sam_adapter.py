"""SAM ViT image encoder with Medical-SAM-Adapter style adapters and a light semantic head.

The encoder is ``segment_anything``'s ``ImageEncoderViT`` built for the working image size
(384 in the paper). Every transformer block gets two bottleneck adapters (D -> D*ratio -> D, GELU):

* a "space" adapter on the attention output, with its own skip:   a = attn(norm1(x)); x = x + (a + A(a))
* an MLP adapter parallel to the block MLP, scaled:               n = norm2(x);   x = x + mlp(n) + s * B(n)

Only the adapters and the head train; the original encoder weights stay frozen. By default
(``adapter_init="zero"``, a deviation from Medical SAM Adapter, which keeps PyTorch's default Linear
init) the adapters' last layers start at zero, so at initialisation the adapted encoder computes
exactly the pretrained one; ``adapter_init="official"`` is Medical SAM Adapter's start.

Two heads (``head``), both from the 256-channel neck output at stride patch_size (SAM: 16) to logits at a 4x finer stride,
resized bilinearly to the input size:
* ``conv``: ulrzoo's light head, two (ConvTranspose x2, LayerNorm2d, GELU) stages and a 1x1 conv,
  randomly initialised;
* ``sam_decoder``: SAM's own two-way mask decoder with one mask token per class and no user prompt
  (``ulrzoo.models.sam_decoder``), loaded from the same official checkpoint, as Medical SAM Adapter trains it.

An official SAM checkpoint (``sam_vit_b_01ec64.pth`` ...) holds an encoder for 1024x1024
inputs; on load its absolute position embedding is resized bicubically to the working grid and
the relative-position tables of the global-attention blocks linearly to the new length.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from functools import partial

import torch
import torch.nn.functional as F
from segment_anything.modeling.common import LayerNorm2d
from segment_anything.modeling.image_encoder import Block, ImageEncoderViT, window_partition, window_unpartition
from torch import nn

from ulrzoo.models.pretrained import load_state_dict_file, resolve_weights_file
from ulrzoo.models.sam_decoder import SamDecoderHead, decoder_state_from_sam
from ulrzoo.models.segmenter import refuse_depth

__all__ = [
    "ADAPTER_INITS",
    "HEADS",
    "SAM_VARIANTS",
    "Adapter",
    "AdaptedBlock",
    "SemanticHead",
    "SamAdapterSeg",
    "resize_pos_embed",
    "resize_rel_pos",
]

# variant -> (embed_dim, depth, num_heads, global_attn_indexes), as in segment_anything's builders.
SAM_VARIANTS: dict[str, tuple[int, int, int, tuple[int, ...]]] = {
    "vit_b": (768, 12, 12, (2, 5, 8, 11)),
    "vit_l": (1024, 24, 16, (5, 11, 17, 23)),
    "vit_h": (1280, 32, 16, (7, 15, 23, 31)),
}

HEADS = ("conv", "sam_decoder")
ADAPTER_INITS = ("zero", "official")   # zero: start as pretrained SAM (ulrzoo); official: nn.Linear's default (MSA)

SAM_PIXEL_MEAN = (123.675, 116.28, 103.53)  # on 0..255
SAM_PIXEL_STD = (58.395, 57.12, 57.375)

_CHECKPOINT_HELP = (
    "Download the official SAM checkpoint for this variant (sam_vit_b_01ec64.pth, sam_vit_l_0b3195.pth or "
    "sam_vit_h_4b8939.pth) from Meta's segment-anything release "
    "(https://github.com/facebookresearch/segment-anything#model-checkpoints) and put it in paths.weights_dir."
)


class Adapter(nn.Module):
    """Bottleneck adapter ``up(GELU(down(x)))``, plus ``x`` when ``skip`` is set.

    With ``zero_init`` ``up`` starts at zero, so that a freshly added adapter changes nothing; without it
    both layers keep nn.Linear's default init, as Medical SAM Adapter's adapters do.
    """

    def __init__(self, dim: int, ratio: float = 0.25, skip: bool = True, zero_init: bool = True) -> None:
        super().__init__()
        hidden = max(1, int(round(dim * ratio)))
        self.skip = skip
        self.down = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.up = nn.Linear(hidden, dim)
        if zero_init:
            nn.init.zeros_(self.up.weight)
            nn.init.zeros_(self.up.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.up(self.act(self.down(x)))
        return x + out if self.skip else out


class AdaptedBlock(nn.Module):
    """A SAM ViT ``Block`` with a space adapter after attention and a scaled MLP adapter.

    It takes over the original block's ``norm1``, ``attn``, ``norm2``, ``mlp`` modules under the
    same attribute names, so the encoder's parameter names stay SAM's (checkpoints load as is);
    the new parameters live under ``space_adapter.*`` and ``mlp_adapter.*``.
    """

    def __init__(self, block: Block, adapter_ratio: float = 0.25, mlp_adapter_scale: float = 0.5,
                 zero_init: bool = True) -> None:
        super().__init__()
        self.norm1 = block.norm1
        self.attn = block.attn
        self.norm2 = block.norm2
        self.mlp = block.mlp
        self.window_size = block.window_size
        dim = block.norm1.normalized_shape[0]
        self.space_adapter = Adapter(dim, adapter_ratio, skip=True, zero_init=zero_init)
        self.mlp_adapter = Adapter(dim, adapter_ratio, skip=False, zero_init=zero_init)
        self.mlp_adapter_scale = mlp_adapter_scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, H, W, D) tokens -> (B, H, W, D)."""
        shortcut = x
        x = self.norm1(x)
        if self.window_size > 0:
            height, width = x.shape[1], x.shape[2]
            x, padded_hw = window_partition(x, self.window_size)
        x = self.space_adapter(self.attn(x))
        if self.window_size > 0:
            x = window_unpartition(x, self.window_size, padded_hw, (height, width))
        x = shortcut + x
        normed = self.norm2(x)
        return x + self.mlp(normed) + self.mlp_adapter_scale * self.mlp_adapter(normed)


class SemanticHead(nn.Module):
    """Neck features (B, C, h, w) at stride patch_size -> class logits (B, K, 4h, 4w) at stride patch_size / 4."""

    def __init__(self, in_channels: int, num_classes: int, channels: int = 64) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            OrderedDict(
                up1=nn.ConvTranspose2d(in_channels, 2 * channels, kernel_size=2, stride=2),
                norm1=LayerNorm2d(2 * channels),
                act1=nn.GELU(),
                up2=nn.ConvTranspose2d(2 * channels, channels, kernel_size=2, stride=2),
                norm2=LayerNorm2d(channels),
                act2=nn.GELU(),
                classifier=nn.Conv2d(channels, num_classes, kernel_size=1),
            )
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.layers(features)


def resize_pos_embed(pos_embed: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Resize a SAM absolute position embedding (1, h, w, D) bicubically to (1, grid[0], grid[1], D)."""
    if pos_embed.ndim != 4:
        raise ValueError(f"pos_embed must be (1, h, w, D), got shape {tuple(pos_embed.shape)}")
    if tuple(pos_embed.shape[1:3]) == tuple(grid):
        return pos_embed
    resized = F.interpolate(pos_embed.permute(0, 3, 1, 2).float(), size=grid, mode="bicubic", align_corners=False)
    return resized.permute(0, 2, 3, 1).to(pos_embed.dtype)


def resize_rel_pos(table: torch.Tensor, length: int) -> torch.Tensor:
    """Resize a relative-position table (L, head_dim) linearly along L to (length, head_dim).

    Same interpolation as SAM's own ``get_rel_pos`` uses when sizes differ at run time.
    """
    if table.ndim != 2:
        raise ValueError(f"rel_pos table must be (L, head_dim), got shape {tuple(table.shape)}")
    if table.shape[0] == length:
        return table
    resized = F.interpolate(table.t()[None].float(), size=length, mode="linear", align_corners=False)
    return resized[0].t().contiguous().to(table.dtype)


class SamAdapterSeg(nn.Module):
    """SAM ViT encoder + adapters + semantic head: RGB (B, 3, H, W) in [0, 1] -> logits (B, num_classes, H, W).

    Args:
        num_classes: output classes.
        img_size: side of the square image the encoder is built for (multiple of ``patch_size``): the
            encoder's internal size. Inputs of another size are resized bilinearly to ``img_size`` (a
            non-square input is stretched) and the logits resized back to the input's size; 1024 runs
            SAM at its native resolution on a 384 image.
        variant: ``vit_b`` | ``vit_l`` | ``vit_h`` (SAM's sizes and global-attention blocks).
        embed_dim, depth, num_heads, global_attn_indexes: override the variant's values (tiny models).
        window_size: windowed-attention size of the non-global blocks (SAM: 14).
        patch_size: ViT patch size (SAM: 16).
        checkpoint: local path of an official SAM checkpoint (full SAM state dict; its
            ``image_encoder.*`` part is used), or None for random initialisation.
        allow_random: when ``checkpoint`` is given but missing, warn once and keep random weights
            instead of raising ``FileNotFoundError``.
        adapter_ratio: adapter bottleneck width as a fraction of ``embed_dim`` (0.25).
        mlp_adapter_scale: scale of the MLP adapter's output (0.5).
        head_channels: width of the conv head's last upsampling stage (the first has twice this).
        head: ``conv`` (ulrzoo's light head) or ``sam_decoder`` (SAM's mask decoder, loaded from ``checkpoint``).
        adapter_init: ``zero`` (the adapted encoder starts as SAM) or ``official`` (Medical SAM Adapter).
        train_encoder: also train the original encoder's weights. False (the paper's adapter protocol): only
            the adapters and the head train, on a frozen pretrained SAM. True trains every weight (meant for
            a randomly initialised encoder; at the quick scale it made no measurable difference).
    """

    rgb_only = True   # the Segmenter contract (ulrzoo.models.segmenter); conf/seg agrees

    def __init__(
        self,
        num_classes: int = 14,
        img_size: int = 384,
        variant: str = "vit_b",
        embed_dim: int | None = None,
        depth: int | None = None,
        num_heads: int | None = None,
        global_attn_indexes: tuple | None = None,
        window_size: int = 14,
        patch_size: int = 16,
        checkpoint: str | os.PathLike | None = None,
        allow_random: bool = True,
        adapter_ratio: float = 0.25,
        mlp_adapter_scale: float = 0.5,
        head_channels: int = 64,
        head: str = "conv",
        adapter_init: str = "zero",
        train_encoder: bool = False,
    ) -> None:
        super().__init__()
        if variant not in SAM_VARIANTS:
            raise ValueError(f"SamAdapterSeg: unknown variant '{variant}'; choose one of {sorted(SAM_VARIANTS)}.")
        base_dim, base_depth, base_heads, base_global = SAM_VARIANTS[variant]
        embed_dim = base_dim if embed_dim is None else int(embed_dim)
        depth = base_depth if depth is None else int(depth)
        num_heads = base_heads if num_heads is None else int(num_heads)
        global_attn_indexes = tuple(int(i) for i in (base_global if global_attn_indexes is None else global_attn_indexes))
        if head not in HEADS:
            raise ValueError(f"SamAdapterSeg: unknown head '{head}' (seg.head); choose one of {', '.join(HEADS)}.")
        if adapter_init not in ADAPTER_INITS:
            raise ValueError(f"SamAdapterSeg: unknown adapter_init '{adapter_init}' (seg.adapter_init); choose one "
                             f"of {', '.join(ADAPTER_INITS)}.")
        if num_classes < 1:
            raise ValueError(f"SamAdapterSeg: num_classes must be >= 1, got {num_classes}.")
        if img_size <= 0 or img_size % patch_size:
            raise ValueError(f"SamAdapterSeg: img_size ({img_size}) must be a positive multiple of patch_size ({patch_size}).")
        if embed_dim % num_heads:
            raise ValueError(f"SamAdapterSeg: embed_dim ({embed_dim}) must be divisible by num_heads ({num_heads}).")
        bad = [i for i in global_attn_indexes if not 0 <= i < depth]
        if bad:
            raise ValueError(f"SamAdapterSeg: global_attn_indexes {bad} are outside the {depth} blocks (0..{depth - 1}).")

        self.num_classes = num_classes
        self.img_size = img_size
        self.patch_size = patch_size
        self.global_attn_indexes = global_attn_indexes
        self.head_kind = head
        self.train_encoder = bool(train_encoder)

        # Same settings as segment_anything's _build_sam, but for img_size.
        self.encoder = ImageEncoderViT(
            img_size=img_size,
            patch_size=patch_size,
            embed_dim=embed_dim,
            depth=depth,
            num_heads=num_heads,
            mlp_ratio=4.0,
            out_chans=256,
            qkv_bias=True,
            norm_layer=partial(nn.LayerNorm, eps=1e-6),
            use_rel_pos=True,
            window_size=window_size,
            global_attn_indexes=global_attn_indexes,
        )
        self.encoder.blocks = nn.ModuleList(
            AdaptedBlock(block, adapter_ratio, mlp_adapter_scale, zero_init=adapter_init == "zero")
            for block in self.encoder.blocks
        )
        self.head = SemanticHead(256, num_classes, head_channels) if head == "conv" else SamDecoderHead(num_classes)
        self.register_buffer("pixel_mean", torch.tensor(SAM_PIXEL_MEAN).view(1, 3, 1, 1) / 255.0, persistent=False)
        self.register_buffer("pixel_std", torch.tensor(SAM_PIXEL_STD).view(1, 3, 1, 1) / 255.0, persistent=False)

        file = resolve_weights_file(
            checkpoint,
            owner=type(self).__name__,
            what=f"SAM {variant} checkpoint",
            how_to_get=_CHECKPOINT_HELP,
            allow_random=allow_random,
        )
        if file is not None:
            self.load_sam_checkpoint(file)
        self._freeze_encoder()

    # ------------------------------------------------------------------ parameters
    @staticmethod
    def _is_adapter_name(name: str) -> bool:
        return ".space_adapter." in name or ".mlp_adapter." in name

    def _freeze_encoder(self) -> None:
        """Freeze the original encoder (unless ``train_encoder``); adapters and head stay trainable."""
        for name, param in self.encoder.named_parameters():
            param.requires_grad = self.train_encoder or self._is_adapter_name("." + name)
        for param in self.head.parameters():
            param.requires_grad = True

    def trainable_parameter_names(self) -> list[str]:
        """Names of the parameters that train (adapters and head; with ``train_encoder`` every one)."""
        return [name for name, param in self.named_parameters() if param.requires_grad]

    # ------------------------------------------------------------------ checkpoint
    def load_sam_checkpoint(self, path: str | os.PathLike) -> None:
        """Load the ``image_encoder.*`` part of an official SAM checkpoint into the encoder, and with the
        ``sam_decoder`` head its ``mask_decoder.*`` / ``prompt_encoder.*`` part into the head (strictly).

        The position embedding and every relative-position table whose length differs (the global
        blocks', when img_size is not 1024) are resized; every other encoder key must match exactly.
        Adapters keep their initialisation.
        """
        owner = type(self).__name__
        state = load_state_dict_file(path, owner=owner)
        prefix = "image_encoder."
        source = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
        if not source:
            raise KeyError(
                f"{owner}: '{path}' has no '{prefix}*' keys; expected a full SAM state dict "
                f"(first keys found: {list(state)[:5]})."
            )
        target = {k: v for k, v in self.encoder.state_dict().items() if not self._is_adapter_name("." + k)}
        missing = [k for k in target if k not in source]
        unexpected = [k for k in source if k not in target]
        if missing or unexpected:
            raise KeyError(
                f"{owner}: SAM checkpoint '{path}' does not match the encoder (variant/depth?). "
                f"Missing {len(missing)} keys, first: {missing[:5]}; unexpected {len(unexpected)}, first: {unexpected[:5]}."
            )
        adapted: dict[str, torch.Tensor] = {}
        for key, want in target.items():
            value = source[key]
            if value.shape != want.shape:
                if key == "pos_embed" and value.ndim == 4 and value.shape[-1] == want.shape[-1]:
                    value = resize_pos_embed(value, tuple(want.shape[1:3]))
                elif key.endswith(("attn.rel_pos_h", "attn.rel_pos_w")) and value.ndim == 2 and value.shape[1] == want.shape[1]:
                    value = resize_rel_pos(value, want.shape[0])
                elif key == "patch_embed.proj.weight" and value.shape[:2] == want.shape[:2]:
                    raise ValueError(
                        f"{owner}: SAM checkpoint '{path}' has {value.shape[-1]}x{value.shape[-1]} patches, this "
                        f"encoder {self.patch_size}x{self.patch_size} (seg.patch_size, from scale.vit.patch_size); "
                        f"build it with patch_size={value.shape[-1]} to load the checkpoint."
                    )
                else:
                    raise ValueError(
                        f"{owner}: checkpoint tensor '{prefix}{key}' has shape {tuple(value.shape)}, the encoder "
                        f"needs {tuple(want.shape)}; is the checkpoint for another variant than this model's?"
                    )
            adapted[key] = value
        result = self.encoder.load_state_dict(adapted, strict=False)
        leftover = [k for k in result.missing_keys if not self._is_adapter_name("." + k)]
        if leftover or result.unexpected_keys:  # cannot happen after the checks above; guard anyway
            raise KeyError(f"{owner}: incomplete load: missing {leftover[:5]}, unexpected {result.unexpected_keys[:5]}")
        if self.head_kind == "sam_decoder":
            self._load_decoder(state, f"{owner} (seg.head=sam_decoder): SAM checkpoint '{path}'")

    def _load_decoder(self, state: dict[str, torch.Tensor], where: str) -> None:
        decoder = decoder_state_from_sam(state, self.num_classes, where)
        want = self.head.state_dict()
        missing = sorted(set(want) - set(decoder))
        wrong = [f"{k} {tuple(decoder[k].shape)} (needs {tuple(v.shape)})" for k, v in want.items()
                 if k in decoder and decoder[k].shape != v.shape]
        if missing or wrong:
            raise KeyError(f"{where} does not fit SAM's mask decoder: missing {missing[:5]}, wrong shapes {wrong[:5]}.")
        self.head.load_state_dict(decoder, strict=True)

    # ------------------------------------------------------------------ forward
    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """RGB [0, 1] -> SAM-normalized input."""
        return (x - self.pixel_mean) / self.pixel_std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """SAM-normalized (B, 3, img_size, img_size) -> neck features (B, 256, img_size/p, img_size/p), p = patch_size."""
        return self.encoder(x)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """RGB [0, 1] -> the adapted encoder's neck features (B, 256, img_size/p, img_size/p) (``afe=hr_seg``)."""
        if tuple(x.shape[-2:]) != (self.img_size, self.img_size):
            x = F.interpolate(x, size=(self.img_size, self.img_size), mode="bilinear", align_corners=False)
        return self.encode(self.normalize(x))

    def forward(self, x: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """RGB (B, 3, H, W) in [0, 1] -> logits (B, num_classes, H, W)."""
        refuse_depth("SamAdapterSeg", depth)
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"SamAdapterSeg expects RGB images (B, 3, H, W) in [0, 1], got shape {tuple(x.shape)}.")
        if not x.is_floating_point():
            raise ValueError(f"SamAdapterSeg expects a float tensor in [0, 1], got dtype {x.dtype}; use x.float() / 255.")
        size = tuple(x.shape[-2:])
        if size != (self.img_size, self.img_size):
            x = F.interpolate(x, size=(self.img_size, self.img_size), mode="bilinear", align_corners=False)
        logits = self.head(self.encode(self.normalize(x)))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
