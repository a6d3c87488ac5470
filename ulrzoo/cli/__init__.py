"""The ``ulrzoo`` command: one console script, one subcommand per task, ``key=value`` arguments throughout.

    ulrzoo train +pipeline=fjl +seg=sam        (also: ulrzoo +pipeline=fjl +seg=sam, python -m ulrzoo ...)
    ulrzoo predict ckpt=RUN input=DIR out=OUT
    ulrzoo --help                              (every subcommand);  ulrzoo SUBCOMMAND --help

Each subcommand is a module here with ``main(argv) -> exit status`` (0 ok, 1 runtime error, 2 usage or config
error); the library rooms below never import this package. ``args`` holds the shared argument toolkit.
"""

from __future__ import annotations

import importlib
import sys

from ulrzoo.cli.args import KeyValueArgs, UsageError, boolean, run_main  # noqa: F401  (the toolkit, for commands)
from ulrzoo.core import logs

# subcommand -> (module under ulrzoo.cli, one line of help)
COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("train", "train (when the recipe trains) and test one run: +pipeline=P +seg=S [Hydra overrides]"),
    "predict": ("predict", "segment images, a folder or a video with a model file: ckpt= input= out="),
    "eval": ("eval", "score a model file on a dataset (zero-shot), into results.json: ckpt= data=..."),
    "export": ("export", "export a model to ONNX / TorchScript / torch.export (+ int8), parity-checked"),
    "bench": ("bench", "speed and memory figures: training, backbones, deploy backends, the data loader"),
    "report": ("report", "the paper's tables and figures from run folders: DIR... [out=DIR]"),
    "zoo": ("zoo", "the baseline zoo: list, show NAME, run NAME [overrides]"),
    "weights": ("weights", "the pretrained files a run needs, found or missing (offline): [overrides] | all=true"),
    "prepare": ("prepare", "SUN RGB-D / NYUv2 as downloaded -> a prepared cache: dataset= src= out="),
    "convert": ("convert", "the authors' released checkpoint -> an ulrzoo model file: ulr2ss SRC OUT"),
    "privacy": ("privacy", "the privacy evaluation: P-non of raw views and model outputs"),
    "attack": ("attack", "train the reconstruction attacker: train lr_size=N"),
    "nav": ("nav", "object-goal navigation: one episode, or `nav evaluate` for the 40-trial protocol"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: ulrzoo SUBCOMMAND [key=value ...]   (ulrzoo SUBCOMMAND --help for its keys)", "",
             "A run without a subcommand is `train`: ulrzoo +pipeline=fjl +seg=sam", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``argv`` (default sys.argv[1:]) to its subcommand; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv and argv[0] in COMMANDS:
        name, rest = argv[0], argv[1:]
    elif not argv or "=" in argv[0] or argv[0].startswith("-"):   # a run, as before subcommands (none: it lists
        # the pipelines and backbones to choose from)
        name, rest = "train", argv
    else:
        print(f"error: unknown subcommand {argv[0]!r}\n\n{usage()}", file=sys.stderr)
        return 2
    if name != "train":   # a run's messages go through Hydra's job logging (console and <job>.log)
        logs.console()
    module = importlib.import_module(f"ulrzoo.cli.{COMMANDS[name][0]}")
    status = module.main(rest)
    return int(status or 0)
