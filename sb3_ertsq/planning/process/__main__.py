"""``python -m sb3_ertsq.planning.process FD``: the planner process (:mod:`sb3_ertsq.planning.process.main`)."""

import sys

from sb3_ertsq.planning.process.main import main

sys.exit(main())
