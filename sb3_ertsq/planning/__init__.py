"""Planning from the tree model (Algorithm 4): its compiled updates, eq. 13, the tree methods' base class, and the
planner process that runs the tree model, I_R and planning beside the learner."""
