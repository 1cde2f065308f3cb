"""The tabular base every algorithm of the package shares (SB3's ``common``): the base class and its learning loop,
the policy, schedules, the compiled pieces of every step (eq. 3, ε-greedy), and model files."""
