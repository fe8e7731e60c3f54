import sys

from cableloop.cli import entry

sys.exit(entry())
