"""Status messages through ``logging``: one logger per module (``logging.getLogger(__name__)``), all under
``ulrzoo``. A run's messages (stage reuse, locks) go to Hydra's job log and console, which Hydra configures for
``ulrzoo train``; every other command calls ``console()`` once so its messages reach the terminal too.

Results a command exists to print (tables, ``results: PATH``, usage) stay on stdout with ``print``.
"""

from __future__ import annotations

import logging
import sys

ROOT = "ulrzoo"
_FORMAT = "[%(name)s] %(message)s"


def console(level: int = logging.INFO) -> None:
    """Show ulrzoo's status messages on stderr, once per process (a no-op when a handler is there already, such as
    Hydra's job logging, or a test's caplog)."""
    logger = logging.getLogger(ROOT)
    if logger.handlers or logging.getLogger().handlers:
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(_FORMAT))
    logger.addHandler(handler)
    logger.setLevel(level)
