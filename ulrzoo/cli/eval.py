"""Evaluate any model file on any dataset (zero-shot): the same test metrics as a run, into results.json.

    ulrzoo eval ckpt=PATH [out=DIR] [device=auto|cpu|cuda] [force=true] [degrade_test=NAME]
                          [config overrides...]
    ulrzoo eval ckpt=outputs/runs/ours-deeplab/quick-seed0 data=folder data.images=D data.labels=L \\
        data.label_map=nyu40

`ckpt` is a run folder or its weights.pt, or the authors' checkpoint converted with `ulrzoo.inference.ulr2ss`.
The overrides choose the data (any `data=` config and its keys); the image size, the degradation and the
depth input are the model's own (a run's stored config; the authors' chain for their checkpoint). Nothing
trains. The model runs through ``ulrzoo.inference.model.ULRModel``, the network every inference path uses. The
results go to `out` (default `<paths.output_dir>/eval/<model>-<model hash>/<data>-<data hash>`): results.json
with an `eval` block (model file and its sha256, data, overrides, data key), the model's `run` identity and the
test metrics, as a run writes them. The model hash is the model file's content (two checkpoints of one run
name never share a folder); the data hash is the resolved data config (folders, label map, splits). A
results.json already in `out` from another model or other data, or one that is not an eval's, is kept:
the eval refuses unless `force=true`.

`degrade_test=NAME` (a `conf/degrade/` name, e.g. `sensor`) makes the test frames with another degradation
than the model's, at the model's LR size: a robustness test (a bicubic-trained model under the native
sensor model). The results record it, and it is part of the data hash.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, boolean, run_main
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.train.evaluate import evaluate

ARGS = KeyValueArgs(
    "ulrzoo eval",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint"},
    optional={"out": ("", "where results.json goes (default <paths.output_dir>/eval/<model>-<hash>/<data>-<hash>)"),
              "device": ("auto", "auto | cpu | cuda[:N]"),
              "force": (False, "overwrite a results.json in out that another model or other data wrote"),
              "degrade_test": ("", "a conf/degrade name: test frames made by it instead of the model's own")},
    types={"force": boolean},
    extra="config overrides choose the dataset: data=sunrgbd data.root=DIR | data=nyuv2 data.root=DIR |\n"
          "  data=folder data.images=DIR data.labels=DIR [data.label_map=nyu40] | data=synthetic",
)


def _summary(results: dict) -> str:
    t, e = results["test"], results["eval"]
    return (f"ulrzoo eval · {results['run'].get('pipeline')} × {results['run'].get('seg')} on {e['data']} "
            f"({t['images']} images)\n  mIoU {t['mIoU']:.4f}   mAcc {t['mAcc']:.4f}   pixel acc {t['pixel_acc']:.4f}"
            f"   ARI {t['ARI']:.4f}   BF {t['BF']:.4f}\nresults: {Path(results['run']['dir']) / 'results.json'}")


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 1 runtime error, 2 usage or config error)."""
    return run_main(ARGS, _eval, argv, errors=(ConfigError,),
                    runtime=(FileNotFoundError, CheckpointFormatError, ValueError, RuntimeError))


def _eval(own: dict, overrides: list[str]) -> int:
    results = evaluate(own["ckpt"], overrides, own["out"] or None, own["device"], own["force"],
                       own["degrade_test"] or None)
    print(_summary(results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
