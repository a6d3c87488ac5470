"""``python -m ulrzoo.report ...``: the ``ulrzoo report`` subcommand."""

import sys

from ulrzoo.cli import main

if __name__ == "__main__":
    sys.exit(main(["report", *sys.argv[1:]]))
