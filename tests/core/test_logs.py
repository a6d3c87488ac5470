"""``console()``'s handler follows ``sys.stderr``: a stream captured by one test and closed since must not turn a
later test's status message into a "--- Logging error ---" traceback (it did, once per CI run order)."""

import io
import logging
import sys

from ulrzoo.core import logs


def test_console_writes_to_the_stderr_of_the_moment(monkeypatch):
    logger = logging.getLogger(logs.ROOT)
    root = logging.getLogger()
    monkeypatch.setattr(logger, "handlers", [])
    monkeypatch.setattr(root, "handlers", [])
    monkeypatch.setattr(logger, "level", logging.NOTSET)
    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    logs.console()
    assert len(logger.handlers) == 1
    logging.getLogger("ulrzoo.some.module").warning("first message")
    assert first.getvalue() == "[ulrzoo.some.module] first message\n"
    first.close()                                   # what a finished test's capture does to its stream
    second = io.StringIO()
    monkeypatch.setattr(sys, "stderr", second)
    logging.getLogger("ulrzoo.some.module").warning("second message")
    assert second.getvalue() == "[ulrzoo.some.module] second message\n"


def test_console_is_a_no_op_when_a_handler_is_there(monkeypatch):
    logger = logging.getLogger(logs.ROOT)
    present = logging.NullHandler()
    monkeypatch.setattr(logger, "handlers", [present])
    logs.console()
    assert logger.handlers == [present]
