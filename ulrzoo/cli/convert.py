"""Import the authors' released ULR2SS checkpoint into an ulrzoo inference checkpoint.

`ulrzoo convert ulr2ss SRC OUT` reads `joint_checkpoint_best.pth` (a dict with
`gen_state_dict` and `seg_state_dict`, keys possibly prefixed `module.` by multi-GPU training),
checks every key and shape against the models built here (RRDBNet 23/64/32 and DeepLabV3+
ResNet-101, 14 classes, no input normalization), and writes OUT atomically as
``format: ulrzoo-inference-1`` (tensors and plain Python types only, so it loads with
``weights_only=True``). `ulrzoo predict ckpt=OUT ...` runs that file.

The source file is read with ``weights_only=True`` only: a file that holds pickled Python objects
is refused rather than unpickled, because unpickling runs arbitrary code.
"""

from __future__ import annotations

import sys

from ulrzoo.cli.args import KeyValueArgs, run_main
from ulrzoo.inference.ulr2ss import convert_ulr2ss

ARGS = KeyValueArgs(
    "ulrzoo convert", positional={"format": "the source's kind: ulr2ss (the authors' released checkpoint)",
                                  "src": "the authors' joint_checkpoint_best.pth",
                                  "out": "the ulrzoo inference checkpoint to write"},
    choices={"format": ("ulr2ss",)}, overrides=False,
    extra="SRC and OUT may also be given as src=PATH out=PATH.")


def main(argv: list[str] | None = None) -> int:
    """CLI entry: `ulr2ss SRC OUT`. Returns the exit status (0 ok, 1 refused file, 2 usage error)."""
    return run_main(ARGS, _convert, argv, runtime=(FileNotFoundError, ValueError))


def _convert(settings: dict, _overrides: list[str]) -> int:
    print(f"wrote {convert_ulr2ss(settings['src'], settings['out'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
