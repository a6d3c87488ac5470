"""Turn SUN RGB-D or NYUv2 as downloaded into a prepared cache (see ``ulrzoo.data.cache``).

    ulrzoo prepare sunrgbd src=/data/sunrgbd out=/data/prepared/sunrgbd-384
    ulrzoo prepare nyuv2 src=nyu_depth_v2_labeled.mat labels40=labels40.mat \\
        split_file=splits.mat out=/data/prepared/nyuv2-384

Every frame is centre-cropped to ``size`` (a frame smaller than the crop is an error listing the
files), its labels are mapped to the paper's 14 classes with ``ulrzoo.data.labels.map_labels``, and
it is assigned to train/val/test:

- ``split=paper`` (the SUN RGB-D default): a seeded random split in the paper's proportions,
  9000/668/667 of 10,335 frames. For another frame count N: val = round(N*668/10335),
  test = round(N*667/10335) (each at least 1 when N >= 3), train = the rest.
- ``split=official`` (the NYUv2 default): the layout's train/test lists (SUN RGB-D allsplit.mat
  5285/5050 or DFormer train.txt/test.txt; NYUv2 ``split_file=splits.mat`` 795/654, or without one a
  seeded random split of the same 795/1449 proportion), then a seeded val carve-out from train.
  Default val size: the paper's val share of the whole dataset, round(N*668/10335) (668 for
  SUN RGB-D, 94 for NYUv2); ``val_size=N`` overrides it in both modes.

The manifest records the rule and the seed, so the same command reproduces the same split.
"""

from __future__ import annotations

import sys

from ulrzoo.cli.args import KeyValueArgs, boolean, run_main
from ulrzoo.data.cache import CacheError
from ulrzoo.data.labels import LabelValueError
from ulrzoo.data.preparation import DATASETS, SPLIT_MODES, PrepareError, prepare
from ulrzoo.data.sources import SourceError

ARGS = KeyValueArgs(
    "ulrzoo prepare", positional={"dataset": "the dataset's layout (also dataset=NAME)"},
    required={"src": "the dataset as downloaded (folder, or the NYUv2 labeled .mat)",
              "out": "the cache folder to create"},
    optional={"size": (384, "centre-crop side (the paper's)"),
              "split": (None, "paper: seeded random 9000/668/667 proportions; official: the layout's lists + val "
                              "carve-out (default: paper for sunrgbd, official for nyuv2)"),
              "seed": (0, "seed of the random split / val carve-out"),
              "val_size": (None, "val frames (default: round(N*668/10335))"),
              "split_file": (None, "NYUv2 splits.mat (trainNdxs/testNdxs, 1-based)"),
              "labels40": (None, "NYUv2 labels40.mat (labels40) or classMapping40.mat (mapClass)"),
              "depth": (True, "store depth when the source has it (false: never)"),
              "force": (False, "replace an existing cache at out (after the new one is complete)")},
    types={"size": int, "seed": int, "val_size": int, "depth": boolean, "force": boolean},
    choices={"dataset": DATASETS, "split": SPLIT_MODES}, overrides=False, doc=__doc__.split("\n", 2)[2],
    old_flags={"--src": "src", "--out": "out", "--size": "size", "--split": "split", "--seed": "seed",
               "--val-size": "val_size", "--split-file": "split_file", "--labels40": "labels40",
               "--no-depth": "depth=false", "--force": "force=true"})


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 2 usage error or a source / cache that cannot be prepared)."""
    return run_main(ARGS, _prepare, argv, errors=(SourceError, LabelValueError, PrepareError, CacheError))


def _prepare(args: dict, _overrides: list[str]) -> int:
    prepare(args["dataset"], args["src"], args["out"], size=args["size"], split=args["split"], seed=args["seed"],
            val_size=args["val_size"], split_file=args["split_file"], labels40=args["labels40"], force=args["force"],
            depth=args["depth"], progress=lambda msg: print(msg, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
