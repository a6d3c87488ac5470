"""The reconstruction attacker (``train``): the RRDB generator of ``conf/sr/rrdb.yaml`` trained to read, not to
segment (pixel L1 + the VGG perceptual term, no segmentation or adversarial term) on the privacy set's train split,
from the image degraded exactly as a run's model sees it; written as a run-format ``weights.pt`` that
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
from ulrzoo.privacy.settings import ATTACK, compose_args
from ulrzoo.privacy.synthetic import PrivacySynthetic
from ulrzoo.train import losses

log = logging.getLogger(__name__)


def parse(argv: list[str]) -> dict:
    """``train key=value ...`` -> the settings (conf/attack/ with the overrides; ``scale`` the chosen option)."""
    if not argv or argv[0] != "train":
        raise ConfigError("usage: ulrzoo attack train data=privacy_synthetic lr_size=16 [key=value]")
    args, choices = compose_args(ATTACK, argv[1:])
    args["scale"] = choices["scale"]
    if args["data"] != "privacy_synthetic":
        raise ConfigError(f"data={args['data']}: the attack trains on the built-in set's train split "
                          "(data=privacy_synthetic); a user folder is for evaluation only")
    for key in ("lr_size", "hr", "sr_in", "steps", "num", "batch", "crop", "seed"):
        value, low = args[key], 0 if key == "seed" else 1   # steps=0 would write an untrained attacker
        whole = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        if isinstance(value, bool) or not whole or int(value) < low:
            raise ConfigError(f"{key}={value}: expected an integer >= {low}")
        args[key] = int(value)
    for key, low_open in (("lr", True), ("l1", False), ("percep", False)):
        value = args[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or value < 0 or (low_open and value == 0):
            raise ConfigError(f"{key}={value}: expected a number {'> 0' if low_open else '>= 0'}")
    if args["l1"] == 0 and args["percep"] == 0:
        raise ConfigError("l1=0 percep=0: the attacker needs a loss term (set l1 or percep above 0)")
    factor, rest = divmod(args["hr"], args["sr_in"])
    if rest or factor & (factor - 1):
        raise ConfigError(f"hr={args['hr']} sr_in={args['sr_in']}: hr must be sr_in times a power of two "
                          "(the RRDB generator upsamples by 2 per step)")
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
    return ["+pipeline=sr_pretrain", "+seg=deeplab", f"scale={args['scale']}", f"degrade.lr_size={args['lr_size']}",
            f"scale.hr={args['hr']}", f"scale.sr_in={args['sr_in']}", f"seed={args['seed']}"]


def training_pairs(cfg, num: int, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(LR uint8 (N, 3, l, l), HR uint8 (N, 3, H, H)) of the train split, through the run's own input chain."""
    degradation = instantiate_part(cfg["degrade"])
    hr_size, lr_size = int(cfg["scale"]["hr"]), int(cfg["degrade"]["lr_size"])
    lrs, hrs = [], []
    for sample in PrivacySynthetic(split="train", num=num):
        lr, _ = prepare_run(sample.rgb, lr_size, hr_size, degradation)
        hr = np.array(Image.fromarray(sample.rgb).resize((hr_size, hr_size), Image.BICUBIC))  # the target
        lrs.append(torch.from_numpy(lr).permute(2, 0, 1))
        hrs.append(torch.from_numpy(hr).permute(2, 0, 1))
    return torch.stack(lrs), torch.stack(hrs)


def train(args: dict) -> Path:
    out_dir_ = Path(args["out"]) if args.get("out") else out_dir(args)
    problem = unwritable(out_dir_)   # before the training data is made: a read-only out= costs nothing
    if problem:
        raise ConfigError(f"out={out_dir_}: {problem}; choose another out= (or paths.output_dir)")
    overrides = attack_overrides(args)
    cfg = compose(overrides)
    torch.manual_seed(int(args["seed"]))
    device = resolve_device(args["device"])
    sr, sr_in = build_sr_part(cfg)
    sr = sr.to(device).train()
    perceptual = float(args["percep"]) > 0
    if perceptual:   # its VGG file: a warning at quick scale (random VGG), an error naming it at paper scale
        check_weights(cfg, parts=("afe",))
    afe = instantiate_part(cfg["afe"]).to(device) if perceptual else None
    started = time.perf_counter()
    lr_u8, hr_u8 = training_pairs(cfg, int(args["num"]), int(args["hr"]))
    prep_s = time.perf_counter() - started
    opt = torch.optim.Adam(sr.parameters(), lr=float(args["lr"]), betas=(0.9, 0.99))
    gen = torch.Generator().manual_seed(int(args["seed"]))
    steps, batch = int(args["steps"]), int(args["batch"])
    history = []
    # The LR frames PIL-bicubic to the SR input size once (as ULRModel.super_resolve does per call); the
    # network is fully convolutional, so it trains on aligned crops (HR crop / factor on the input side).
    x_up = upsample_input(lr_u8.float().div(255), sr_in)
    factor = int(args["hr"]) // sr_in
    crop = min(int(args["crop"]), int(args["hr"])) // factor * factor
    for step in range(steps):
        idx = torch.randint(0, len(lr_u8), (batch,), generator=gen)
        top, left = (int(v) * factor for v in torch.randint(0, sr_in - crop // factor + 1, (2,), generator=gen))
        x = x_up[idx, :, top // factor:(top + crop) // factor, left // factor:(left + crop) // factor].to(device)
        hr = hr_u8[idx, :, top:top + crop, left:left + crop].float().div(255).to(device)
        out = sr(x)
        terms = {"l1": losses.pixel_l1(out, hr)}
        if afe is not None:
            with torch.no_grad():
                f_real = afe(hr)
            terms["percep"] = losses.perceptual_l1(f_real, afe(out))
        loss = float(args["l1"]) * terms["l1"] + (float(args["percep"]) * terms["percep"] if afe is not None else 0)
        losses.check_finite(terms, step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 50 == 0 or step == steps - 1:
            history.append({"step": step, "loss": float(loss.detach()), **{k: float(v.detach()) for k, v in terms.items()}})
            log.info(f"[attack lr{args['lr_size']}] step {step}/{steps} loss {history[-1]['loss']:.4f}")
    seconds = time.perf_counter() - started
    out_dir_.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in sr.state_dict().items()}
    atomic_torch_save(out_dir_ / "weights.pt", run_weights_file({"sr": state}, cfg, overrides))
    results = {"attack": {"lr_size": int(args["lr_size"]), "scale": args["scale"], "hr": int(args["hr"]),
                          "sr_in": int(args["sr_in"]), "steps": steps, "batch": batch, "crop": crop,
                          "train_images": int(args["num"]),
                          "loss_weights": {"l1": float(args["l1"]), "percep": float(args["percep"])},
                          "history": history, "seconds": {"total": seconds, "data": prep_s},
                          "weights": "weights.pt", "overrides": overrides}}
    path = atomic_write_json(out_dir_ / "results.json", results)
    print(f"results: {path}")
    return path
