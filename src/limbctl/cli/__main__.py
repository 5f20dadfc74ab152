"""``python -m limbctl.cli``: the ``limbctl`` command (:func:`limbctl.cli.main`)."""

import sys

from limbctl.cli import main

if __name__ == "__main__":
    sys.exit(main())
