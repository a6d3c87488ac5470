"""``ulrzoo nav ckpt=RUN|oracle target=chair start=corridor seed=0 [out=DIR] [settings]``; ``ulrzoo nav evaluate ...``

One episode of object-goal navigation (Algorithm 1) in the simulated house with that model (or the
ground-truth ``oracle``): writes episode.json, map.png (top-down, trajectory, waypoints, target) and
frames.png (the 16x16 input, the SR output, the segmentation) into ``out`` (default
``<paths.output_dir>/nav/<name>-<sha8>/<target>-<start>-seed<seed>``: one folder per model file; replacing an
episode of another model, other settings or another trial is a warning that names the difference). ``ulrzoo nav evaluate`` is the
40-trial protocol (:mod:`ulrzoo.cli.nav_evaluate`). Both take the navigation settings (conf/nav, Hydra
overrides such as ``algorithm.max_steps=300``); ``--help`` lists them.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, UsageError, run_main
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.core.io import CorruptFileError
from ulrzoo.nav.config import load_nav_config, settings_help

log = logging.getLogger(__name__)

ARGS = KeyValueArgs(
    "ulrzoo nav",
    required={"ckpt": "a run folder, weights.pt or inference checkpoint; or `oracle` (ground-truth labels)",
              "target": "sofa | chair | table | painting (any of the paper's classes but background)"},
    optional={"start": ("corridor", "corridor | room | X,Y,YAW"),
              "seed": ("0", "the repeat, an integer >= 0: it draws the actuation noise"),
              "house": ("0", "the house, an integer >= 0: plan seed protocol.world_seed + house"),
              "out": (None, "output folder (default <paths.output_dir>/nav/<name>-<sha8>/<target>-<start>-seed<seed>)"),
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
    return run_main(ARGS.usage(), _episode, argv, errors=(UsageError, ConfigError),
                    runtime=(CheckpointFormatError, CorruptFileError))


def parse_seed(text: str, key: str = "seed") -> int:
    """``seed=`` (the repeat number) or ``house=`` as an integer >= 0, or one ConfigError naming it."""
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if seed < 0:
        what = "the repeat: it draws the actuation noise" if key == "seed" else "the house: plan seed world_seed + house"
        raise ConfigError(f"nav: {key}={text}: must be an integer >= 0 ({what})")
    return seed


def _episode(argv: list[str]) -> int:
    from ulrzoo.nav.episode import check_out, episode_key, read_episode, run_episode, write_episode
    from ulrzoo.nav.protocol import model_folder, model_name
    from ulrzoo.nav.segmenter import load_segmenter

    own, overrides = ARGS.split(argv)
    seed = parse_seed(own["seed"])
    house = parse_seed(own["house"], "house")
    cfg = load_nav_config(overrides)
    if own["out"]:
        check_out(Path(own["out"]))   # before the model loads
    segmenter = load_segmenter(own["ckpt"], own["device"], int(cfg.render.oracle_size), str(cfg.model.backend),
                               str(cfg.model.precision))
    name = "oracle" if own["ckpt"] == "oracle" else model_name(own["ckpt"], segmenter.loaded)
    out = Path(own["out"] or Path(cfg.paths.output_dir) / "nav" / model_folder(name, segmenter)
               / ((f"house{house}-" if house else "") + f"{own['target']}-{own['start']}-seed{seed}"))
    check_out(out)
    made = out / "episode.json"
    if made.is_file():   # never overwrite another episode without a word
        old, why = read_episode(made, episode_key(cfg, segmenter, own["target"], own["start"], seed, house))
        if old is None:
            log.warning("nav: %s holds another episode, which this one replaces: %s", made,
                        why.removeprefix("it is another episode: "))
        else:
            log.info("nav: running the episode in %s again (the same model, settings and trial)", made)
    episode = run_episode(segmenter, cfg, own["target"], own["start"], seed, house=house)
    path = write_episode(episode, out)
    r = episode.record
    print(f"{r['target']} from {r['start']} (seed {r['seed']}): {'success' if r['success'] else 'failure'} "
          f"({r['stop_reason']}), {r['steps']} steps, {r['path_length_m']:.2f} m, {r['frames_segmented']} frames, "
          f"{r['seconds']['per_frame'] * 1000:.1f} ms/frame")
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
