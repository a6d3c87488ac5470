"""How fast the training loader feeds a prepared cache (images/s, degradation included).

    ulrzoo bench loader root=/tmp/fake384 make_fake=500      # write a fake 384 cache first
    ulrzoo bench loader root=/tmp/fake384 workers=2 batch=16 batches=50

The figure is the steady-state rate of ``train_dataloader()``: the first batch (worker start-up)
is not timed; the loader is cycled when it has fewer batches than asked.
"""

from __future__ import annotations

import sys
import time

from ulrzoo.cli.args import KeyValueArgs, boolean, run_main
from ulrzoo.data.cache import CacheError
from ulrzoo.data.loader_speed import make_fake_cache, measure

ARGS = KeyValueArgs(
    "ulrzoo bench loader", positional={"root": "a prepared cache folder (also root=DIR)"},
    optional={"workers": (2, "loader worker processes"), "batch": (16, "batch size"),
              "batches": (50, "timed batches"),
              "hr_size": (None, "resize on load to this side (default: the cache's)"),
              "lr_size": (16, "the ULR side"),
              "make_fake": (None, "first write a fake cache of N training images at fake_size to root"),
              "fake_size": (384, "the fake cache's side"),
              "force": (False, "with make_fake: replace an existing cache at root")},
    types={"workers": int, "batch": int, "batches": int, "hr_size": int, "lr_size": int, "make_fake": int,
           "fake_size": int, "force": boolean},
    overrides=False, doc=__doc__.split("\n", 2)[2],
    old_flags={"--workers": "workers", "--batch": "batch", "--batches": "batches", "--hr-size": "hr_size",
               "--lr-size": "lr_size", "--make-fake": "make_fake", "--fake-size": "fake_size", "--force": "force=true"})


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 2 usage error or a cache that cannot be read or replaced)."""
    return run_main(ARGS, _bench, argv, errors=(CacheError,))


def _bench(args: dict, _overrides: list[str]) -> int:
    if args["make_fake"] is not None:
        t = time.perf_counter()
        make_fake_cache(args["root"], args["make_fake"], args["fake_size"], force=args["force"])
        print(f"wrote fake cache {args['root']}: {args['make_fake']} train images at {args['fake_size']} "
              f"in {time.perf_counter() - t:.1f}s", flush=True)
    r = measure(args["root"], args["workers"], args["batch"], args["batches"], args["hr_size"], args["lr_size"])
    print(f"train loader: {r['images_per_s']:.1f} images/s ({r['images']} images in {r['seconds']:.2f}s; "
          f"workers={r['workers']}, batch={r['batch']}, hr={r['hr_size']}, lr={r['lr_size']}, root={args['root']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
