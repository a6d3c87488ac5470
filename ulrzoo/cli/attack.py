"""``ulrzoo attack train data=privacy_synthetic lr_size=16 [key=value ...]``: the attacker.

A reconstruction network trained to read, not to segment: at quick scale the pixel-shuffle generator of
``conf/sr/shuffle.yaml`` (384 out from the LR frame itself), at paper scale the RRDB of ``conf/sr/rrdb.yaml``;
on the privacy set's *train* split (other scenes, faces and names than the test split), with pixel L1 plus
L1 and edge terms inside the ground-truth boxes of text and faces (``ulrzoo.train.losses.region_l1``,
``region_edge``), and the VGG perceptual term only where its pretrained file is present (``scale=paper``); no
segmentation or adversarial term. Its input is the set's image degraded exactly as a run's model would see it
(``inference.prepare_run``: centre square -> the HR size -> the run's degradation), its target the HR image.

It writes ``OUT/weights.pt`` in the run format (``ulrzoo-run-1``, the SR part and the composed
``+pipeline=sr_pretrain`` config), so ``checkpoint.load_checkpoint`` reads it back like any run, and
``ulrzoo privacy ... attack=OUT`` scores its outputs ("P-non under attack"). Step progress is logged (stderr);
the last line printed is ``results: <path>``.

Without ``out=`` it writes to ``<paths.output_dir>/privacy/attack-lr<lr_size>-<scale>``: by default
``outputs/privacy/attack-lr16-quick`` (``paths.output_dir`` is ``$ULRZOO_OUTPUT``, else ``outputs``, as for runs).
Bad settings (``lr_size=abc``, ``batch=0``, ``steps=0``) are one line and exit status 2, before anything trains.

The settings are Hydra config, ``ulrzoo/conf/attack/`` (``train.yaml``; ``scale=quick|paper`` is
``scale/<name>.yaml``, which sets arch, hr, sr_in, steps and num), listed below with their defaults.
"""

from __future__ import annotations

import sys

from ulrzoo.cli.args import run_main
from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy.attacker import parse, train
from ulrzoo.privacy.settings import ATTACK, help_text
from ulrzoo.train.losses import NonFiniteLossError


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    doc = __doc__ + "\n" + help_text(ATTACK) if any(a in ("-h", "--help", "help") for a in argv) else __doc__
    return run_main(doc, lambda args: train(parse(args)), argv, (ConfigError,), runtime=(NonFiniteLossError,))


if __name__ == "__main__":
    sys.exit(main())
