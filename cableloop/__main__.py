import sys

from cableloop.cli import main

sys.exit(main())
