"""``python -m ulrzoo ...``: the ``ulrzoo`` command (``ulrzoo.cli``)."""

import sys

from ulrzoo.cli import main

if __name__ == "__main__":
    sys.exit(main())
