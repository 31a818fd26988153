import sys

from flexmpc.cli import main

sys.exit(main())
