"""The TreeModel replay component in its own process (docs/planner.md): shared arrays, the rate-limited ring, the
planner's main loop (``python -m sb3_ertsq.planning.process``) and the learner's handle on it."""
