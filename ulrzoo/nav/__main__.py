"""``python -m ulrzoo.nav ckpt=RUN|oracle target=chair start=corridor seed=0 [out=DIR] [overrides]``

One episode of object-goal navigation (Algorithm 1) in the simulated house with that model (or the
ground-truth ``oracle``): writes episode.json, map.png (top-down, trajectory, waypoints, target) and
frames.png (the 16x16 input, the SR output, the segmentation) into ``out``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ulrzoo.cli import KeyValueArgs, UsageError
from ulrzoo.errors import ConfigError
from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.episode import run_episode, write_episode
from ulrzoo.nav.segmenter import load_segmenter

ARGS = KeyValueArgs(
    "python -m ulrzoo.nav",
    required={"ckpt": "a run folder, weights.pt or inference checkpoint; or `oracle` (ground-truth labels)",
              "target": "sofa | chair | table | painting (any of the paper's classes but background)"},
    optional={"start": ("corridor", "corridor | room | X,Y,YAW"), "seed": ("0", "the repeat: layout and start"),
              "out": (None, "output folder (default outputs/nav/<ckpt name>/<target>-<start>-seed<seed>)"),
              "device": ("cpu", "cpu | cuda | auto")},
    overrides=True, extra="Other key=value arguments override conf/nav/default.yaml (e.g. algorithm.max_steps=300).")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        print(ARGS.usage())
        return 0
    try:
        own, overrides = ARGS.split(argv)
        cfg = load_nav_config(overrides)
        segmenter = load_segmenter(own["ckpt"], own["device"], int(cfg.render.oracle_size))
        episode = run_episode(segmenter, cfg, own["target"], own["start"], int(own["seed"]))
    except UsageError as err:
        print(f"error: {err}\n\n{ARGS.usage()}", file=sys.stderr)
        return 2
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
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
