"""The foundations every other room of the package builds on, none of them about reinforcement learning.

- :mod:`~sb3_ertsq.core.numba_cache`: numba's on-disk cache keyed by the package's sources (installed first of all);
- :mod:`~sb3_ertsq.core.structs`: the compiled step's argument, one StructRef of named arrays, bound once per call;
- :mod:`~sb3_ertsq.core.records`: hyperparameters as one compiled record per algorithm;
- :mod:`~sb3_ertsq.core.rng`: the compiled PRNG (xoshiro256**) whose state is a learned array;
- :mod:`~sb3_ertsq.core.validation`, :mod:`~sb3_ertsq.core.faults`: argument checks, and the fault codes a kernel
  returns when it refuses a step;
- :mod:`~sb3_ertsq.core.files`, :mod:`~sb3_ertsq.core.interrupts`: atomic writes, deferred Ctrl-C.
"""
