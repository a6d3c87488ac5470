"""ulrzoo: semantic segmentation from ultra-low-resolution RGB, the paper's method and its baselines.

The rooms (docs/ARCHITECTURE.md): ``config`` (compose, validate, plan, stages) -> ``data``, ``models``,
``metrics`` -> ``train`` (the LightningModule, the run) and ``inference`` (ULRModel, model files) -> ``deploy``,
``privacy``, ``nav``, ``report``, ``zoo``, ``weights``; ``core`` is the base of all; ``cli`` holds the commands
(``ulrzoo --help``).
"""

from ulrzoo import _moved

__version__ = "0.2.0"

_moved.install()   # old import paths (ulrzoo.run, ulrzoo.pipeline, ...) for one release
