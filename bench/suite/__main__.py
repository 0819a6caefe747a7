"""``python -m bench.suite``: the suite's runner, as ``python -m bench suite``."""

import sys

from bench.suite.runner import main

sys.exit(main())
