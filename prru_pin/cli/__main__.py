"""``python -m prru_pin.cli``: the CLI in this process (the console script is in ``_entry``)."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
