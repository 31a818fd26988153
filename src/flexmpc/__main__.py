"""``python -m flexmpc``: the command line, as ``flexmpc``."""

import sys

from flexmpc.cli import main

sys.exit(main())
