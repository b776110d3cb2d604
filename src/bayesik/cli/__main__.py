"""``python -m bayesik.cli``."""

import sys

from bayesik.cli import main

sys.exit(main())
