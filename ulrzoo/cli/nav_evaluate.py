"""``ulrzoo nav evaluate ckpt=A [ckpt=B ...] [out=DIR] [device=cpu] [settings]``

The paper's navigation protocol for each model: 4 targets x 2 starts x 5 repeats = 40 trials (conf/nav
``protocol``), each repeat a seeded perturbation of the furniture layout and the start pose. Per model it
writes ``<out>/<name>/episodes/<target>-<start>-seed<r>.json`` (an episode already there is reused: a killed
evaluation resumes) and ``<out>/<name>/results.json``: success rate, SPL, mean steps, temporal
consistency, time per episode split into render / model / planning, per target and per start.
``ckpt=oracle`` scores the ground-truth segmentation (the algorithm's ceiling). Each finished trial is a status
message on stderr; the summary lines and ``results: PATH`` are printed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, UsageError, run_main
from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.config import load_nav_config, settings_help

ARGS = KeyValueArgs(
    "ulrzoo nav evaluate",
    required={},
    optional={"out": ("outputs/nav/eval", "output folder (one subfolder per model)"),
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
    return run_main(ARGS.usage(), _evaluate, argv, errors=(UsageError, ConfigError))


def _evaluate(argv: list[str]) -> int:
    from ulrzoo.nav.protocol import evaluate_model

    ckpts = [a.partition("=")[2] for a in argv if a.startswith("ckpt=")]
    rest = [a for a in argv if not a.startswith("ckpt=")]
    if not ckpts or any(not c for c in ckpts):
        raise UsageError("give at least one ckpt=RUN (a run folder or weights.pt) or ckpt=oracle")
    own, overrides = ARGS.split(rest)
    cfg = load_nav_config(overrides)
    paths = [evaluate_model(c, cfg, Path(own["out"]), own["device"]) for c in ckpts]
    for p in paths:
        s = json.loads(p.read_text())["summary"]
        print(f"{p.parent.name}: success {s['success']:.3f}, SPL {s['spl']:.3f}, steps {s['mean_steps']:.1f}, "
              f"temporal consistency {s['temporal_consistency']:.3f}, {s['seconds_per_episode']['episode']:.1f} s/episode")
    for p in paths:
        print(f"results: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
