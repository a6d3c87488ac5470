import sys

from ulrzoo.cli import main

sys.exit(main(["privacy", *sys.argv[1:]]))
