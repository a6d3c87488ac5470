"""``python -m ulrzoo.weights ...``: the ``ulrzoo weights`` subcommand."""

import sys

from ulrzoo.cli import main

if __name__ == "__main__":
    sys.exit(main(["weights", *sys.argv[1:]]))
