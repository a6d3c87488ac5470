"""Import paths of the modules that moved into rooms (release 0.2), kept for one release.

``import ulrzoo.run`` (or ``from ulrzoo.pipeline import ULRPipeline``) gives the module at its new path with a
DeprecationWarning, and ``python -m ulrzoo.predict ...`` runs the ``ulrzoo predict`` subcommand with one. A finder
maps the old name onto the module already imported under its new name, so classes keep one identity.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

# old module -> (new module, the subcommand its `python -m` ran, or None for a library module)
MOVED: dict[str, tuple[str, str | None]] = {
    "ulrzoo.errors": ("ulrzoo.core.errors", None),
    "ulrzoo.io": ("ulrzoo.core.io", None),
    "ulrzoo.viz": ("ulrzoo.core.viz", None),
    "ulrzoo.compose": ("ulrzoo.config.compose", None),
    "ulrzoo.plan": ("ulrzoo.config.plan", None),
    "ulrzoo.identity": ("ulrzoo.config.identity", None),
    "ulrzoo.stages": ("ulrzoo.config.stages", None),
    "ulrzoo.pipeline": ("ulrzoo.train.module", None),
    "ulrzoo.losses": ("ulrzoo.train.losses", None),
    "ulrzoo.callbacks": ("ulrzoo.train.callbacks", None),
    "ulrzoo.resume": ("ulrzoo.train.resume", None),
    "ulrzoo.loggers": ("ulrzoo.train.loggers", None),
    "ulrzoo.run": ("ulrzoo.train.run", None),
    "ulrzoo.summary": ("ulrzoo.train.summary", None),
    "ulrzoo.sweeper": ("ulrzoo.train.sweeper", None),
    "ulrzoo.checkpoint": ("ulrzoo.inference.checkpoint", None),
    "ulrzoo.convert": ("ulrzoo.inference.ulr2ss", "convert"),
    "ulrzoo.eval": ("ulrzoo.train.evaluate", "eval"),
    "ulrzoo.predict": ("ulrzoo.inference.predict", "predict"),
    "ulrzoo.export": ("ulrzoo.deploy.export", "export"),
    "ulrzoo.bench": ("ulrzoo.cli.bench", "bench"),
    "ulrzoo.nav.evaluate": ("ulrzoo.nav.protocol", "nav evaluate"),
    "ulrzoo.privacy.attack": ("ulrzoo.privacy.attacker", "attack"),
}
# packages whose `python -m` entry stays (a __main__.py that runs the subcommand): ulrzoo.weights, ulrzoo.zoo,
# ulrzoo.report, ulrzoo.privacy, ulrzoo.nav; ulrzoo.data.preparation and ulrzoo.privacy.attacker run theirs too.


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}; the old import path goes in the next release", DeprecationWarning,
                  stacklevel=3)


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self) -> None:
        self._specs: dict[str, importlib.machinery.ModuleSpec] = {}

    def find_spec(self, name, path=None, target=None):
        if name not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(name, self, is_package=False)

    def create_module(self, spec):
        new, _ = MOVED[spec.name]
        _warn(spec.name, new)
        module = importlib.import_module(new)
        self._specs[module.__name__] = module.__spec__   # the import system sets __spec__ to the alias's next:
        return module                                    # exec_module puts the module's own back

    def exec_module(self, module) -> None:
        module.__spec__ = self._specs.pop(module.__name__, module.__spec__)

    def get_code(self, name):
        """`python -m OLD ...` (runpy asks for code to run as __main__): the subcommand, with a warning."""
        new, command = MOVED[name]
        if command is None:
            return compile(f"raise SystemExit('{name} is a library module (now {new}); it has no command')",
                           name, "exec")
        source = ("import sys\nfrom ulrzoo.cli import main\n"
                  f"print('warning: python -m {name} is deprecated; use: ulrzoo {command} ...', file=sys.stderr)\n"
                  f"sys.exit(main({command.split()!r} + sys.argv[1:]))\n")
        return compile(source, name, "exec")

    def is_package(self, name) -> bool:
        return False


def install() -> None:
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
