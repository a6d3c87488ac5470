"""``ulrzoo nav evaluate ckpt=A [ckpt=B ...] [out=DIR] [device=cpu] [settings]``

The paper's navigation protocol for each model: 4 targets x 2 starts x 5 repeats = 40 trials (conf/nav
``protocol``), each repeat a seeded perturbation of the furniture layout and the start pose. Per model it
writes ``<out>/<name>-<sha8>/episodes/<target>-<start>-seed<r>.json`` (an episode already there, made with the same
model file, settings and trial, is reused: a killed evaluation resumes) and ``<out>/<name>-<sha8>/results.json``:
success rate, SPL, mean steps, temporal consistency, time per episode split into render / model / planning, per
target and per start. ``out`` defaults to ``<paths.output_dir>/nav/eval`` ($ULRZOO_OUTPUT, as runs).
``ckpt=oracle`` scores the ground-truth segmentation (the algorithm's ceiling). Each finished trial is a status
message on stderr; the summary lines and ``results: PATH`` are printed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, UsageError, run_main
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.core.io import CorruptFileError
from ulrzoo.nav.config import load_nav_config, settings_help

ARGS = KeyValueArgs(
    "ulrzoo nav evaluate",
    required={},
    optional={"out": (None, "output folder, one subfolder per model (default <paths.output_dir>/nav/eval)"),
              "device": ("cpu", "cpu | cuda | auto")},
    overrides=True,
    extra="ckpt=RUN|oracle may be given several times (one evaluation each). Other key=value arguments are the "
          "settings below (e.g. protocol.repeats=1).")


def usage() -> str:
    return f"{ARGS.usage()}\n\n{settings_help()}"


def main(argv: list[str] | None = None) -> int:
    """``ulrzoo nav evaluate``; returns the exit status (2: usage or config error)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help", "help") for a in argv):
        print(usage())
        return 0
    return run_main(ARGS.usage(), _evaluate, argv, errors=(UsageError, ConfigError),
                    runtime=(CheckpointFormatError, CorruptFileError))


def _evaluate(argv: list[str]) -> int:
    from ulrzoo.nav.episode import check_out
    from ulrzoo.nav.protocol import evaluate_model
    from ulrzoo.nav.segmenter import load_segmenter

    ckpts = [a.partition("=")[2] for a in argv if a.startswith("ckpt=")]
    rest = [a for a in argv if not a.startswith("ckpt=")]
    if not ckpts or any(not c for c in ckpts):
        raise UsageError("give at least one ckpt=RUN (a run folder or weights.pt) or ckpt=oracle")
    own, overrides = ARGS.split(rest)
    cfg = load_nav_config(overrides)
    out = check_out(Path(own["out"] or Path(cfg.paths.output_dir) / "nav" / "eval"))
    # every model is loaded before the first trial: a bad second ckpt= is named now, not after 40 episodes
    segmenters = [load_segmenter(c, own["device"], int(cfg.render.oracle_size), str(cfg.model.backend),
                                 str(cfg.model.precision)) for c in ckpts]
    paths = [evaluate_model(c, cfg, out, own["device"], segmenter=s) for c, s in zip(ckpts, segmenters, strict=True)]
    for p in paths:
        s = json.loads(p.read_text())["summary"]
        print(f"{p.parent.name}: success {s['success']:.3f}, SPL {s['spl']:.3f}, steps {s['mean_steps']:.1f}, "
              f"temporal consistency {s['temporal_consistency']:.3f}, {s['seconds_per_episode']['episode']:.1f} s/episode")
    for p in paths:
        print(f"results: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
