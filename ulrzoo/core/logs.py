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


class _CurrentStderr(logging.StreamHandler):
    """A handler that writes to whatever ``sys.stderr`` is at the time of each message, not the stream it was made
    with: a stream captured by a test (or replaced by a tool) and closed since would otherwise turn every later
    message into a "--- Logging error ---" traceback."""

    @property
    def stream(self):  # noqa: ANN201 - the StreamHandler attribute, read at each emit
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:  # StreamHandler.__init__ and setStream assign it; the live stderr wins
        pass


def console(level: int = logging.INFO) -> None:
    """Show ulrzoo's status messages on stderr, once per process (a no-op when a handler is there already, such as
    Hydra's job logging, or a test's caplog)."""
    logger = logging.getLogger(ROOT)
    if logger.handlers or logging.getLogger().handlers:
        return
    handler = _CurrentStderr()
    handler.setFormatter(logging.Formatter(_FORMAT))
    logger.addHandler(handler)
    logger.setLevel(level)
