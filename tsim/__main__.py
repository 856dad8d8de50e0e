"""python -m tsim."""

import sys

from tsim.cli import main

sys.exit(main())
