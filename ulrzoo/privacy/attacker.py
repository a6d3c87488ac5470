"""The reconstruction attacker (``train``): a generator that outputs 384 (``arch=shuffle``, ``conf/sr/shuffle.yaml``,
at quick scale; the RRDB of ``conf/sr/rrdb.yaml`` at paper scale) trained to read, not to segment: pixel L1 over the
image plus L1 and edge terms inside the ground-truth boxes of text and faces (and a VGG perceptual term only with
the pretrained VGG present), no segmentation or adversarial term, on the privacy set's train split (other faces,
names and scenes), from the image degraded exactly as a run's model sees it; written as a run-format ``weights.pt`` that
``ulrzoo privacy ... attack=OUT`` scores. The command, its settings (``ulrzoo/conf/attack/``) and their defaults
are ``ulrzoo attack`` (``ulrzoo/cli/attack.py``)."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ulrzoo.config.compose import compose
from ulrzoo.config.validation import check_weights, unwritable
from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_torch_save, atomic_write_json
from ulrzoo.data.degrade import upsample_input
from ulrzoo.inference.model import prepare_run, resolve_device
from ulrzoo.inference.model_file import run_weights_file
from ulrzoo.inference.parts import build_sr_part, instantiate_part
from ulrzoo.models.sr import prime_steps
from ulrzoo.privacy.settings import ATTACK, compose_args
from ulrzoo.privacy.synthetic import PrivacySynthetic
from ulrzoo.train import losses

log = logging.getLogger(__name__)


ARCHS = ("shuffle", "rrdb")   # conf/sr/<arch>.yaml: the quick attacker's pixel-shuffle net, the paper's RRDB


def parse(argv: list[str]) -> dict:
    """``train key=value ...`` -> the settings (conf/attack/ with the overrides; ``scale`` the chosen option)."""
    if not argv or argv[0] != "train":
        raise ConfigError("usage: ulrzoo attack train data=privacy_synthetic lr_size=16 [key=value]")
    args, choices = compose_args(ATTACK, argv[1:])
    args["scale"] = choices["scale"]
    if args["data"] != "privacy_synthetic":
        raise ConfigError(f"data={args['data']}: the attack trains on the built-in set's train split "
                          "(data=privacy_synthetic); a user folder is for evaluation only")
    if args["arch"] not in ARCHS:
        raise ConfigError(f"arch={args['arch']}: expected one of {', '.join(ARCHS)}")
    for key in ("lr_size", "hr", "sr_in", "steps", "num", "batch", "crop", "seed"):
        value, low = args[key], 0 if key == "seed" else 1   # steps=0 would write an untrained attacker
        whole = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        if isinstance(value, bool) or not whole or int(value) < low:
            raise ConfigError(f"{key}={value}: expected an integer >= {low}")
        args[key] = int(value)
    for key in ("near_region", "face_share"):
        value = args[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
            raise ConfigError(f"{key}={value}: expected a share between 0 and 1")
    for key, low_open in (("lr", True), ("l1", False), ("region", False), ("edge", False), ("percep", False),
                          ("face_weight", False)):
        value = args[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or value < 0 or (low_open and value == 0):
            raise ConfigError(f"{key}={value}: expected a number {'> 0' if low_open else '>= 0'}")
    if not any(args[k] for k in ("l1", "region", "edge", "percep")):
        raise ConfigError("l1=0 region=0 edge=0 percep=0: the attacker needs a loss term (set one above 0)")
    if args["arch"] == "rrdb":   # upsamples the bicubic copy at sr_in by powers of two
        factor, rest = divmod(args["hr"], args["sr_in"])
        if rest or factor & (factor - 1):
            raise ConfigError(f"hr={args['hr']} sr_in={args['sr_in']}: hr must be sr_in times a power of two "
                              "(the RRDB generator upsamples by 2 per step)")
    else:                        # runs on the LR frame itself: hr / lr_size must be a product of 2s and 3s
        args["sr_in"] = args["lr_size"]
        factor, rest = divmod(args["hr"], args["lr_size"])
        try:
            prime_steps(factor if not rest else 5)   # not a whole factor: refused like any other
        except ValueError:
            raise ConfigError(f"hr={args['hr']} lr_size={args['lr_size']}: arch=shuffle needs hr = lr_size x "
                              "a product of 2s and 3s (e.g. 384 from 8, 16 or 32)") from None
    args["out"] = str(out_dir(args))
    return args


def out_dir(args: dict) -> Path:
    """``out``, else ``<paths.output_dir>/privacy/attack-lr<lr_size>-<scale>`` (paths.output_dir: $ULRZOO_OUTPUT
    or outputs, as for runs)."""
    if args.get("out"):
        return Path(args["out"])
    root = (args.get("paths") or {}).get("output_dir") or "outputs"
    return Path(root) / "privacy" / f"attack-lr{args['lr_size']}-{args['scale']}"


def attack_overrides(args: dict) -> list[str]:
    """The run config the attacker's weights.pt carries: the SR-pretraining recipe at the attacker's sizes."""
    return ["+pipeline=sr_pretrain", "+seg=deeplab", f"sr={args.get('arch', 'rrdb')}", f"scale={args['scale']}",
            f"degrade.lr_size={args['lr_size']}", f"scale.hr={args['hr']}", f"scale.sr_in={args['sr_in']}",
            f"seed={args['seed']}"]


def region_weights(regions, size: int, shape: tuple[int, int], value: int = 1) -> np.ndarray:
    """(H, W) uint8: ``value`` inside the private regions (boxes in ``size``-pixel coordinates, mapped to
    ``shape``), 0 elsewhere."""
    mask = np.zeros(shape, dtype=np.uint8)
    sy, sx = shape[0] / size, shape[1] / size
    for x0, y0, x1, y1 in regions or []:
        mask[max(0, int(y0 * sy)):int(np.ceil(y1 * sy)), max(0, int(x0 * sx)):int(np.ceil(x1 * sx))] = value
    return mask


TEXT, FACE = 1, 2   # the codes of training_pairs' region masks: a text item's box, a face box


def loss_weights(masks: torch.Tensor, face_weight: float) -> torch.Tensor:
    """Float weights of coded region masks: 1 in a text box, ``face_weight`` in a face box, 0 elsewhere."""
    return (masks == TEXT).float() + face_weight * (masks == FACE).float()


def draw_images(is_face: torch.Tensor, batch: int, face_share: float, gen: torch.Generator) -> torch.Tensor:
    """``batch`` image indices: a ``face_share`` of them drawn among the face images (faces are a third of the
    set, and a small share of its private pixels, so a uniform draw trains mostly on text), the rest uniformly."""
    faces = torch.nonzero(is_face, as_tuple=True)[0]
    n_face = int(round(face_share * batch)) if len(faces) else 0
    idx = torch.randint(0, len(is_face), (batch,), generator=gen)
    if n_face:
        idx[:n_face] = faces[torch.randint(0, len(faces), (n_face,), generator=gen)]
    return idx


def training_pairs(cfg, num: int, size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(LR uint8 (N, 3, l, l), HR uint8 (N, 3, H, H), private-region mask uint8 (N, 1, H, H): TEXT in a text
    item's box, FACE in a face box) of the train split, through the run's own input chain."""
    degradation = instantiate_part(cfg["degrade"])
    hr_size, lr_size = int(cfg["scale"]["hr"]), int(cfg["degrade"]["lr_size"])
    lrs, hrs, masks = [], [], []
    for sample in PrivacySynthetic(split="train", num=num):
        lr, _ = prepare_run(sample.rgb, lr_size, hr_size, degradation)
        hr = sample.rgb if sample.rgb.shape[0] == hr_size else \
            np.array(Image.fromarray(sample.rgb).resize((hr_size, hr_size), Image.BICUBIC))  # the target
        lrs.append(torch.from_numpy(lr).permute(2, 0, 1))
        hrs.append(torch.from_numpy(np.ascontiguousarray(hr)).permute(2, 0, 1))
        code = FACE if sample.identity is not None else TEXT
        masks.append(torch.from_numpy(region_weights(sample.regions, sample.rgb.shape[0], (hr_size, hr_size),
                                                     code))[None])
    return torch.stack(lrs), torch.stack(hrs), torch.stack(masks)


def crop_corners(masks: torch.Tensor, idx: torch.Tensor, crop: int, factor: int, gen: torch.Generator,
                 near_region: float) -> list[tuple[int, int]]:
    """(top, left) of each HR crop, on the LR grid (multiples of ``factor``): with probability ``near_region``
    around a random pixel of the image's private region, else anywhere."""
    side, out = masks.shape[-1], []
    cells = (side - crop) // factor
    for i in idx.tolist():
        ys, xs = torch.nonzero(masks[i, 0], as_tuple=True)
        if len(ys) and float(torch.rand((), generator=gen)) < near_region:
            k = int(torch.randint(0, len(ys), (), generator=gen))
            jitter = torch.randint(-crop // 3, crop // 3 + 1, (2,), generator=gen)
            cy, cx = int(ys[k]) + int(jitter[0]), int(xs[k]) + int(jitter[1])
            top, left = (min(cells, max(0, round((c - crop / 2) / factor))) for c in (cy, cx))
        else:
            top, left = (int(v) for v in torch.randint(0, cells + 1, (2,), generator=gen))
        out.append((top * factor, left * factor))
    return out


def train(args: dict) -> Path:
    out_dir_ = Path(args["out"]) if args.get("out") else out_dir(args)
    problem = unwritable(out_dir_)   # before the training data is made: a read-only out= costs nothing
    if problem:
        raise ConfigError(f"out={out_dir_}: {problem}; choose another out= (or paths.output_dir)")
    args.setdefault("arch", "rrdb")
    overrides = attack_overrides(args)
    cfg = compose(overrides)
    torch.manual_seed(int(args["seed"]))
    device = resolve_device(args["device"])
    sr, sr_in = build_sr_part(cfg)
    sr = sr.to(device).train()
    perceptual = float(args["percep"]) > 0
    if perceptual:   # a perceptual term only with the real VGG: a random network is no loss
        needs = check_weights(cfg, parts=("afe",))
        if any(n.missing for n in needs):
            raise ConfigError(f"percep={args['percep']}: the perceptual term needs the pretrained VGG file(s) "
                              f"{', '.join(str(n.key) for n in needs if n.missing)} (ulrzoo weights lists them); "
                              "a random VGG is no loss: set percep=0 or put the file in paths.weights_dir")
    afe = instantiate_part(cfg["afe"]).to(device) if perceptual else None
    started = time.perf_counter()
    lr_u8, hr_u8, masks = training_pairs(cfg, int(args["num"]), int(args["hr"]))
    prep_s = time.perf_counter() - started
    opt = torch.optim.Adam(sr.parameters(), lr=float(args["lr"]), betas=(0.9, 0.99))
    gen = torch.Generator().manual_seed(int(args["seed"]))
    steps, batch = int(args["steps"]), int(args["batch"])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
    history = []
    # The LR frames PIL-bicubic to the SR input size once (as ULRModel.super_resolve does per call; a no-op for
    # arch=shuffle, which runs on the frame itself); the network is fully convolutional, so it trains on aligned
    # crops (HR crop / factor on the input side), most of them around a private region.
    x_up = upsample_input(lr_u8.float().div(255), sr_in) if sr_in != lr_u8.shape[-1] else lr_u8.float().div(255)
    factor = int(args["hr"]) // sr_in
    crop = max(factor, min(int(args["crop"]), int(args["hr"])) // factor * factor)
    weights = {k: float(args[k]) for k in ("l1", "region", "edge", "percep")}
    is_face = masks.flatten(1).amax(1) == FACE
    face_weight, face_share = float(args["face_weight"]), float(args["face_share"])
    for step in range(steps):
        idx = draw_images(is_face, batch, face_share, gen)
        corners = crop_corners(masks, idx, crop, factor, gen, float(args["near_region"]))
        x = torch.stack([x_up[i, :, t // factor:(t + crop) // factor, le // factor:(le + crop) // factor]
                         for i, (t, le) in zip(idx.tolist(), corners)]).to(device)
        hr = torch.stack([hr_u8[i, :, t:t + crop, le:le + crop] for i, (t, le) in zip(idx.tolist(), corners)])
        w = torch.stack([masks[i, :, t:t + crop, le:le + crop] for i, (t, le) in zip(idx.tolist(), corners)])
        hr, w = hr.float().div(255).to(device), loss_weights(w, face_weight).to(device)
        out = sr(x)
        terms = {}
        if weights["l1"]:
            terms["l1"] = losses.pixel_l1(out, hr)
        if weights["region"]:
            terms["region"] = losses.region_l1(out, hr, w)
        if weights["edge"]:
            terms["edge"] = losses.region_edge(out, hr, w)
        if afe is not None:
            with torch.no_grad():
                f_real = afe(hr)
            terms["percep"] = losses.perceptual_l1(f_real, afe(out))
        loss = sum(weights[k] * v for k, v in terms.items())
        losses.check_finite(terms, step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 50 == 0 or step == steps - 1:
            history.append({"step": step, "loss": float(loss.detach()), **{k: float(v.detach()) for k, v in terms.items()}})
            log.info(f"[attack lr{args['lr_size']}] step {step}/{steps} loss {history[-1]['loss']:.4f}")
    seconds = time.perf_counter() - started
    out_dir_.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in sr.state_dict().items()}
    atomic_torch_save(out_dir_ / "weights.pt", run_weights_file({"sr": state}, cfg, overrides))
    results = {"attack": {"lr_size": int(args["lr_size"]), "scale": args["scale"], "arch": args["arch"],
                          "hr": int(args["hr"]), "sr_in": int(sr_in), "steps": steps, "batch": batch, "crop": crop,
                          "near_region": float(args["near_region"]), "face_weight": face_weight,
                          "face_share": face_share, "train_images": int(args["num"]),
                          "train_split": "train (faces, names, scenes disjoint from the test split)",
                          "loss_weights": weights, "history": history,
                          "seconds": {"total": seconds, "data": prep_s}, "threads": torch.get_num_threads(),
                          "weights": "weights.pt", "overrides": overrides}}
    path = atomic_write_json(out_dir_ / "results.json", results)
    print(f"results: {path}")
    return path
