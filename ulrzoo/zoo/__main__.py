"""``python -m ulrzoo.zoo ...``: the ``ulrzoo zoo`` subcommand."""

import sys

from ulrzoo.cli import main

if __name__ == "__main__":
    sys.exit(main(["zoo", *sys.argv[1:]]))
