"""`python -m avlib <command>`: the command line of avlib.cli."""
import sys

from avlib.cli import main

if __name__ == "__main__":
    sys.exit(main())
