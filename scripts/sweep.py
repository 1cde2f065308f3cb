"""Tune an algorithm's hyperparameters with Optuna: the same as ``sb3-ertsq sweep`` (docs/sweeps.md).

python scripts/sweep.py --algo ertsq --env MazeEnv-v0 --n-trials 20 --n-timesteps 100000
python scripts/sweep.py --algo dynaq --env CartPole-v1 -p bins=6 "bounds=[[-2.4,-3,-0.21,-3.5],[2.4,3,0.21,3.5]]"
"""

from __future__ import annotations

import sys

from sb3_ertsq.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["sweep", *sys.argv[1:]], prog="sweep.py"))
