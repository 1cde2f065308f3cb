"""``python -m sb3_ertsq.zoo``: rl-zoo3's scripts with the package's algorithms (:mod:`sb3_ertsq.zoo`)."""

from sb3_ertsq.zoo import main

if __name__ == "__main__":
    main()
