"""The learned models the algorithms plan or replay from, each a :class:`~sb3_ertsq.models.component.ModelComponent`.

- :mod:`~sb3_ertsq.models.tree`: the tree model of section 3.2 (Algorithm 3, eqs. 4-11, 14-20);
- :mod:`~sb3_ertsq.models.state_memory`: I_R, the recorded real states (Algorithm 2, step 4);
- :mod:`~sb3_ertsq.models.dyna_model`: Dyna-Q's last-seen table model (Algorithm 1);
- :mod:`~sb3_ertsq.models.sample_model`: Dyna-Q's sample model for stochastic envs (counted outcomes);
- :mod:`~sb3_ertsq.models.experience_table`: the experience table of Q-learning with replay (ref. [18]);
- :mod:`~sb3_ertsq.models.repair`: mending a tree or I_R that a planner process left half-changed.

The models hold and update their arrays; how an algorithm plans or replays from them lives in its own folder.
"""
