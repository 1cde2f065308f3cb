"""Train one of sb3_ertsq's algorithms from the command line — the same as ``sb3-ertsq train``.

Usage::

    python scripts/train.py --algo ertsq --env MazeEnv-v0 --seed 0 --tensorboard-log runs --save-path runs/ertsq_maze
    python scripts/train.py --algo erqlearning --env MountainCarEnv-v0 -p replacement=reward --total-timesteps 100000
    tensorboard --logdir runs

Hyperparameters come from ``sb3_ertsq/hyperparams/<algo>.yml`` (rl-zoo3 format), ``-p key=value`` overrides them; the
model goes to ``<save-path>.zip`` and the run's full configuration to ``<save-path>.config.yml``. All options:
``python scripts/train.py --help``; what is logged: docs/tensorboard.md.
"""

import sys

from sb3_ertsq.cli import train_main

if __name__ == "__main__":
    sys.exit(train_main(prog="scripts/train.py"))
