"""`python -m hybridplan`: the same as the `hybridplan` command."""

import sys

from hybridplan.cli import main

sys.exit(main())
