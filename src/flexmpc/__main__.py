"""``python -m flexmpc``: the command line, as ``flexmpc``."""

from flexmpc.cli import main

if __name__ == "__main__":
    main()
