"""``ulrzoo nav ckpt=RUN|oracle target=chair start=corridor seed=0 [out=DIR] [settings]``; ``ulrzoo nav evaluate ...``

One episode of object-goal navigation (Algorithm 1) in the simulated house with that model (or the
ground-truth ``oracle``): writes episode.json, map.png (top-down, trajectory, waypoints, target) and
frames.png (the 16x16 input, the SR output, the segmentation) into ``out``. ``ulrzoo nav evaluate`` is the
40-trial protocol (:mod:`ulrzoo.cli.nav_evaluate`). Both take the navigation settings (conf/nav, Hydra
overrides such as ``algorithm.max_steps=300``); ``--help`` lists them.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, UsageError, run_main
from ulrzoo.core.errors import ConfigError
from ulrzoo.nav.config import load_nav_config, settings_help

ARGS = KeyValueArgs(
    "ulrzoo nav",
    required={"ckpt": "a run folder, weights.pt or inference checkpoint; or `oracle` (ground-truth labels)",
              "target": "sofa | chair | table | painting (any of the paper's classes but background)"},
    optional={"start": ("corridor", "corridor | room | X,Y,YAW"), "seed": ("0", "the repeat: layout and start"),
              "out": (None, "output folder (default outputs/nav/<ckpt name>/<target>-<start>-seed<seed>)"),
              "device": ("cpu", "cpu | cuda | auto")},
    overrides=True, extra="`ulrzoo nav evaluate --help`: the 40-trial protocol. Other key=value arguments are the "
                          "settings below (e.g. algorithm.max_steps=300 world.rooms=[1,1] engine._target_=pkg.Class).")


def usage() -> str:
    return f"{ARGS.usage()}\n\n{settings_help()}"


def main(argv: list[str] | None = None) -> int:
    """``ulrzoo nav``: one episode, or ``evaluate ...`` (the protocol); returns the exit status (2: usage or config
    error)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "evaluate":
        from ulrzoo.cli import nav_evaluate

        return nav_evaluate.main(argv[1:])
    if any(a in ("-h", "--help", "help") for a in argv):
        print(usage())
        return 0
    return run_main(ARGS.usage(), _episode, argv, errors=(UsageError, ConfigError))


def _episode(argv: list[str]) -> int:
    from ulrzoo.nav.episode import run_episode, write_episode
    from ulrzoo.nav.segmenter import load_segmenter

    own, overrides = ARGS.split(argv)
    cfg = load_nav_config(overrides)
    segmenter = load_segmenter(own["ckpt"], own["device"], int(cfg.render.oracle_size))
    episode = run_episode(segmenter, cfg, own["target"], own["start"], int(own["seed"]))
    name = "oracle" if own["ckpt"] == "oracle" else Path(own["ckpt"]).name
    out = Path(own["out"] or Path("outputs") / "nav" / name / f"{own['target']}-{own['start']}-seed{own['seed']}")
    path = write_episode(episode, out)
    r = episode.record
    print(f"{r['target']} from {r['start']} (seed {r['seed']}): {'success' if r['success'] else 'failure'} "
          f"({r['stop_reason']}), {r['steps']} steps, {r['path_length_m']:.2f} m, {r['frames_segmented']} frames, "
          f"{r['seconds']['per_frame'] * 1000:.1f} ms/frame")
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
