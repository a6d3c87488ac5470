"""``python -m ulrzoo.nav ...``: the ``ulrzoo nav`` subcommand (one episode, or ``evaluate``)."""

import sys

from ulrzoo.cli import main

sys.exit(main(["nav", *sys.argv[1:]]))
