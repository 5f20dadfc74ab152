"""``python -m limbctl``: the ``limbctl`` command (:mod:`limbctl.cli`)."""

import sys

from limbctl.cli import main

if __name__ == "__main__":
    sys.exit(main())
